"""``octool tune``: the search space's errors, and a two-trial search on a local Ray cluster.

The search runs smoke-sized imitation runs (3 DAgger iterations of 2 episodes, 1 epoch, 2
validation episodes) on ``--ray local`` (this machine's 2 CPUs, 127.0.0.1 only).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from octoolbox_cli.main import main
from octoolbox_learn.config import resolve
from octoolbox_learn.experiments.tune import Dimension, SpaceError, parse_space

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def fnn():
    return resolve("cartpole", "swingup", "fnn")


@pytest.mark.parametrize("entry, message", [
    ("train.lr", "write SECTION.FIELD=DISTRIBUTION:ARGS"),
    ("lr=uniform:1:2", "write SECTION.FIELD=DISTRIBUTION:ARGS"),
    ("optim.lr=uniform:1e-4:1e-3", "unknown section 'optim'; allowed: policy, expert, dagger"),
    ("train.rate=uniform:1e-4:1e-3", "train has no field 'rate'; allowed: epochs, batch_size, lr"),
    ("train.lr=normal:0:1", "unknown distribution 'normal'; allowed: uniform, loguniform, randint"),
    ("train.lr=loguniform:0:1e-3", "loguniform needs 0 < LOW; got 0.0"),
    ("train.lr=uniform:1e-3:1e-4", "LOW 0.001 must be below HIGH 0.0001"),
    ("train.lr=uniform:small:1e-4", "'small' is not a real number"),
    ("train.lr=uniform:1e-4", "uniform takes two bounds"),
    ("train.lr=uniform:1e-4:inf", "'inf' is not a finite number"),
    ("train.epochs=uniform:1:5", "train.epochs is an integer: use randint or choice"),
    ("train.lr=randint:1:5", "train.lr is a real number: use uniform, loguniform or choice"),
    ("policy.planner.dtype=uniform:1:2", "policy.planner.dtype is text: use choice"),
    ("train.epochs=choice:", "choice needs candidates"),
    ("train.epochs=choice:3,many", "'many' is not an integer"),
    ("policy.name=choice:fnn,rnn", "policy.name is chosen by --policy"),
    ("dagger.algo=choice:dagger", "dagger.algo is chosen by --algo"),
    ("policy.hidden=randint:0:8", "policy.hidden=0 is refused: policy.hidden must be a pos"),
    ("train.lr=choice:0.01,-1", "train.lr=-1.0 is refused: TrainConfig.lr must be a finite"),
    ("pinet.noise_std=loguniform:0.1:5", "unknown section 'pinet'; allowed: policy, expert"),
    ("policy.planner.noise_std=loguniform:0.1:5", "policy 'fnn' does not plan"),
])
def test_bad_entries_name_the_bad_part_and_what_is_allowed(fnn, entry, message):
    with pytest.raises(SpaceError) as info:
        parse_space([entry], fnn)
    assert message in str(info.value) and repr(entry) in str(info.value)
    assert "\n" not in str(info.value)


def test_a_field_given_twice_or_no_field_is_refused(fnn):
    with pytest.raises(SpaceError, match="train.lr is given twice"):
        parse_space(["train.lr=uniform:1e-4:1e-3", "train.lr=choice:1e-3"], fnn)
    with pytest.raises(SpaceError, match="at least one --space"):
        parse_space([], fnn)


def test_entries_become_typed_dimensions():
    pinet = resolve("cartpole", "swingup", "pinet")
    dims = parse_space(["policy.planner.noise_std=loguniform:0.1:5", "train.epochs=randint:1:3",
                        "train.lr_min=choice:none,1e-5", "expert.horizon=choice:10,20"], pinet)
    assert dims == (Dimension("policy.planner.noise_std", "loguniform", (0.1, 5.0)),
                    Dimension("train.epochs", "randint", (1, 3)),
                    Dimension("train.lr_min", "choice", (None, 1e-5)),
                    Dimension("expert.horizon", "choice", (10, 20)))
    assert dims[0].text == "policy.planner.noise_std=loguniform:0.1:5.0"


def test_randint_includes_both_ends():
    import numpy as np

    domain = Dimension("train.epochs", "randint", (2, 4)).domain()
    draws = domain.sample(size=300, random_state=np.random.default_rng(0))
    assert set(draws) == {2, 3, 4}


@pytest.mark.parametrize("args, message", [
    (["--space", "train.rate=uniform:1:2", "--out", "OUT"], "train has no field 'rate'"),
    (["--space", "train.lr=gauss:1:2", "--out", "OUT"], "unknown distribution 'gauss'"),
    (["--space", "train.lr=uniform:1e-3:1e-2", "--ray", "auto", "--out", "rel/out"],
     "--out 'rel/out' is relative"),
    (["--space", "train.lr=uniform:1e-3:1e-2", "--ray", "head:6379", "--out", "OUT"],
     "'head:6379' is not a cluster address"),
    # nothing listens on the loopback's port 1 (tcpmux, privileged)
    (["--space", "train.lr=uniform:1e-3:1e-2", "--ray", "ray://127.0.0.1:1",
      "--out", "OUT"], "cannot reach the Ray cluster at 127.0.0.1:1"),
])
def test_cli_errors_are_one_line_with_exit_2(tmp_path, args, message):
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    result = CliRunner().invoke(main, ["tune", "--policy", "fnn", *args])
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert len(errors) == 1 and message in errors[0], result.output
    assert not (tmp_path / "out").exists()  # nothing written by a command that did not start


def run_rows(run_dir: Path) -> list[dict]:
    path = run_dir / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def start_and_kill_after_one_iteration(args: list[str], out: Path) -> dict[Path, list[dict]]:
    """Run ``octool ARGS`` in its own process group; kill the group (the driver and the Ray
    processes it started) once a trial has committed an iteration; the rows committed then."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "octoolbox_cli.main", *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not any(run_rows(d) for d in out.glob("trials/*")):
            assert proc.poll() is None, "the search ended before it was killed"
            assert time.monotonic() < deadline, "no iteration committed within 300 s"
            time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return {d: run_rows(d) for d in out.glob("trials/*")}


@pytest.mark.slow
def test_search_writes_ordinary_runs_with_the_sampled_values_and_resumes(tmp_path):
    out = tmp_path / "search"
    args = ["tune", "--policy", "fnn", "--iterations", "3", "--set", "dagger.episodes=2",
            "--set", "train.epochs=1", "--trials", "2", "--grace-period", "3", "--ray", "local",
            "--space", "train.lr=loguniform:1e-4:1e-2", "--space", "policy.hidden=randint:8:32",
            "--space", "dagger.val_episodes=choice:2", "--out", str(out)]
    # the driver is killed mid-search; the same command again finishes it
    before = start_and_kill_after_one_iteration(args, out)
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "tune.json").read_text())
    assert [t["trial"] for t in summary["trials"]] == ["00000", "00001"]

    base = resolve("cartpole", "swingup", "fnn", overrides={
        "dagger.iterations": 3, "dagger.episodes": 2, "train.epochs": 1}).to_dict()
    best = None
    for trial in summary["trials"]:
        run_dir = out / trial["run_dir"]
        config = json.loads((run_dir / "config.json").read_text())
        params = trial["params"]
        assert set(params) == {"train.lr", "policy.hidden", "dagger.val_episodes"}
        assert 1e-4 <= params["train.lr"] <= 1e-2 and 8 <= params["policy.hidden"] <= 32
        expected = json.loads(json.dumps(base))
        for key, value in params.items():
            section, name = key.split(".")
            expected[section][name] = value
        assert config == expected  # the run is the base configuration with the sampled values
        rows = run_rows(run_dir)
        assert [r["iteration"] for r in rows] == [0, 1, 2] and trial["iterations"] == 3
        # iterations committed before the kill were resumed from, not run again
        assert rows[:len(before.get(run_dir, []))] == before.get(run_dir, [])
        assert (run_dir / "policy.pt").is_file() and (run_dir / "state.pt").is_file()
        assert trial["best_val_success"] == max(r["val_success"] for r in rows)
        assert trial["status"] == "finished" and trial["trial"] in result.output
        key = (trial["best_val_success"], -(trial["best_val_cost"] or float("inf")))
        if best is None or key > best[0]:
            best = (key, trial["trial"])
    assert sum(map(len, before.values())) >= 1
    assert summary["best"]["trial"] == best[1]
    assert summary["best"]["config"] == json.loads(
        (out / summary["best"]["run_dir"] / "config.json").read_text())
    assert f"run directory {summary['best']['run_dir']}" in result.output

    # a trial is an ordinary run: octool evaluate takes it
    run_dir = out / summary["best"]["run_dir"]
    result = CliRunner().invoke(main, ["evaluate", str(run_dir), "--trials", "2", "--perturb",
                                       "baseline", "--quiet"])
    assert result.exit_code == 0, result.output
    assert (run_dir / "evaluation.json").is_file()

    # another search in the same directory is refused (before Ray starts)
    other = [a.replace("1e-2", "1e-1") for a in args]
    result = CliRunner().invoke(main, other)
    assert result.exit_code == 2 and "holds a search with another space" in result.output


def test_a_directory_of_something_else_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    result = CliRunner().invoke(main, ["tune", "--policy", "fnn", "--space",
                                       "train.lr=uniform:1e-3:1e-2", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "is not empty and holds no search" in result.output
    assert not Path(tmp_path, "tune").exists()
