"""``octoolbox_learn.execution.cluster``: the ``--ray`` addresses, their errors, and a local
cluster on
127.0.0.1.

Only loopback addresses are used; the one local cluster asks for 1 CPU and no dashboard.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from octoolbox_learn.execution.cluster import (
    CLUSTER_INSTALL,
    ClusterError,
    check_address,
    check_out_dir,
    connect,
)

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address", ["", "localhost", "127.0.0.1:6379", "ray://", "ray://host",
                                     "ray://host:port", "ray://host:70000", "http://h:10001"])
def test_other_address_forms_are_refused_naming_the_allowed_ones(address):
    with pytest.raises(ClusterError) as info:
        connect(address)
    message = str(info.value)
    assert repr(address) in message and "'local', 'auto' or 'ray://HOST:PORT'" in message
    assert "\n" not in message


@pytest.mark.parametrize("address", ["local", "auto", "ray://head.example:10001",
                                     "ray://[::1]:10001"])
def test_allowed_forms_pass_the_check(address):
    assert check_address(address) == address


def test_unreachable_client_address_fails_at_once():
    port = free_port()
    start = time.monotonic()
    with pytest.raises(ClusterError, match=f"cannot reach the Ray cluster at 127.0.0.1:{port}"):
        connect(f"ray://127.0.0.1:{port}", timeout=2)
    # a hang guard, not a speed test: Ray's own client retries a dead head for over 30 s
    assert time.monotonic() - start < 20


def test_auto_with_a_dead_head_fails_at_once(monkeypatch):
    port = free_port()
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    start = time.monotonic()
    with pytest.raises(ClusterError, match=f"cannot reach the Ray cluster at .*:{port}"):
        connect("auto", timeout=2)
    assert time.monotonic() - start < 20  # Ray's own GCS connection retries for minutes


def test_cpus_are_the_clusters_own_unless_local():
    with pytest.raises(ClusterError, match="apply to --ray local only"):
        connect("ray://127.0.0.1:10001", num_cpus=2)


def test_relative_out_needs_a_local_cluster(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_out_dir("local", "runs/a") == tmp_path / "runs" / "a"
    assert check_out_dir("auto", "/shared/runs") == Path("/shared/runs")
    for address in ("auto", "ray://head:10001"):
        with pytest.raises(ClusterError, match="'runs/a' is relative.*filesystem all nodes share"):
            check_out_dir(address, "runs/a")
    with pytest.raises(ClusterError, match="not a cluster address"):
        check_out_dir("head:6379", "/shared")


@pytest.mark.slow
def test_local_cluster_runs_tasks_on_loopback_and_stops():
    import ray

    before = os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    with connect("local", num_cpus=1) as cluster:
        assert (cluster.cpus, cluster.gpus, cluster.nodes) == (1.0, 0.0, 1)
        assert [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]

        @ray.remote(num_cpus=1)
        def where() -> tuple[int, str]:
            from octoolbox_learn.execution.cluster import node_name

            return os.getpid(), node_name()

        pid, node = ray.get(where.remote())
        assert pid != os.getpid() and node == "127.0.0.1"
        with pytest.raises(ClusterError, match="already connected"):
            connect("local", num_cpus=1)
    assert not ray.is_initialized()
    assert os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER") == before


# run with ray hidden (the without_module fixture)
NO_RAY = r'''
import json, sys
from octoolbox_learn.execution.cluster import ClusterError, connect
out = {}
try:
    connect("local")
except ClusterError as exc:
    out["connect"] = str(exc)
from click.testing import CliRunner
from octoolbox_cli.main import main
args = sys.argv[1:]
result = CliRunner().invoke(main, args)
out["cli"] = [result.exit_code, result.output]
out["ray_loaded"] = "ray" in sys.modules
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def without_ray(tmp_path_factory, without_module) -> dict:
    out = tmp_path_factory.mktemp("noray") / "tune"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    args = ["tune", "--policy", "fnn", "--space", "train.lr=loguniform:1e-4:1e-2",
            "--out", str(out)]
    code = without_module("ray", NO_RAY)
    result = subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                            text=True, env=env, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_missing_extra_names_the_install(without_ray):
    assert not without_ray["ray_loaded"]
    assert CLUSTER_INSTALL in without_ray["connect"] and "\n" not in without_ray["connect"]


def test_cli_says_it_in_one_line_with_exit_2(without_ray):
    code, output = without_ray["cli"]
    errors = [line for line in output.splitlines() if line.startswith("Error:")]
    assert code == 2 and "Traceback" not in output, output
    assert len(errors) == 1 and CLUSTER_INSTALL in errors[0], output
