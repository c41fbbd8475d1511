"""The executor: one result whatever runs the pieces, retries of dead workers, resumes.

The truths checked are outcomes: evaluation files written by one process, by two local
workers and by a local Ray cluster are equal cell for cell; a piece whose worker process
killed itself (a marker file says it did) ran again and returned; a piece that raises is
reported by name and the pieces needing it are not run; a driver killed after its first
piece finished is rerun and runs none of the pieces it had finished.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from octoolbox_cli.main import main
from octoolbox_learn.execution.executor import (
    InlineBackend,
    Piece,
    PieceFailures,
    PoolBackend,
    execute,
    make_backend,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = dict(preset="smoke", tasks=("swingup",), policies=("fnn",), trials=2,
            overrides={"iterations": 1, "episodes": 4}, progress=False)


# ---------------------------------------------------------------- pieces for the tests
def value(x, *, log, progress):
    return x


def dies_once(marker, x, *, log, progress):
    """Kills its own process the first time (it leaves ``marker`` behind), then returns."""
    marker = Path(marker)
    if not marker.exists():
        marker.write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def always_dies(*, log, progress):
    os.kill(os.getpid(), signal.SIGKILL)


def raises(*, log, progress):
    raise ValueError("bad piece input 42")


def _collect(results):
    return lambda value: results.append(value) or None


# ---------------------------------------------------------------- local pool
def test_pool_retries_a_piece_whose_worker_died_and_reports_failures_by_name(tmp_path):
    results: list = []
    pieces = [
        Piece("first", value, (1,), finish=_collect(results)),
        Piece("killed once", dies_once, (str(tmp_path / "marker"), 2),
              finish=_collect(results)),
        Piece("raises", raises),
        Piece("needs raises", value, (3,), needs=("raises",), finish=_collect(results)),
        Piece("always dies", always_dies),
        Piece("after first", value, (4,), needs=("first",), finish=_collect(results)),
    ]
    lines: list[str] = []
    with pytest.raises(PieceFailures) as info:
        execute(pieces, PoolBackend(2, max_retries=1), lines.append)
    assert (tmp_path / "marker").exists()  # the first attempt did kill itself
    assert sorted(results) == [1, 2, 4]  # ... and the retry returned
    failures = info.value.failures
    assert set(failures) == {"raises", "needs raises", "always dies"}
    assert failures["raises"] == "ValueError: bad piece input 42"
    assert "raises" in failures["needs raises"] and "not run" in failures["needs raises"]
    assert "died 2 times" in failures["always dies"]
    assert any(line.startswith("FAILED raises: ValueError") for line in lines)
    assert sum(line.startswith("done ") for line in lines) == 3


def test_finished_pieces_are_skipped_and_bad_input_is_named():
    ran: list = []
    pieces = [Piece("a", value, (1,), done=lambda: True, finish=_collect(ran)),
              Piece("b", value, (2,), needs=("a",), finish=_collect(ran))]
    lines: list[str] = []
    execute(pieces, InlineBackend(lines.append), lines.append)
    assert ran == [2] and "1 piece(s) had finished earlier" in lines[-1]
    with pytest.raises(ValueError, match="unknown pieces"):
        execute([Piece("a", value, (1,), needs=("nothing",))], InlineBackend(print))
    with pytest.raises(ValueError, match="jobs must be an integer >= 1; got 0"):
        make_backend(0)


# ---------------------------------------------------------------- the same numbers
def _cells(out: Path) -> dict:
    found = {}
    for path in sorted(out.rglob("evaluation.json")):
        data = json.loads(path.read_text())
        found[str(path.relative_to(out))] = (data["cells"], data.get("sweep"))
    return found


@pytest.fixture
def ray_pieces():
    """Ray, able to run the pieces above (this test module, which Ray's workers cannot
    import, is sent by value); each test starts and stops its own local cluster."""
    ray = pytest.importorskip("ray")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    assert not ray.is_initialized()  # the backend stopped its cluster


@pytest.mark.slow
def test_one_process_two_workers_and_ray_give_the_same_evaluations(tmp_path, ray_pieces):
    from octoolbox_learn.experiments.reproduce import reproduce

    for name, backend in (("jobs1", {"jobs": 1}), ("jobs2", {"jobs": 2}),
                          ("ray", {"ray": "local"})):
        reproduce(tmp_path / name, log=lambda line: None, **TINY, **backend)
    one = _cells(tmp_path / "jobs1")
    assert set(one) == {"experts/swingup/evaluation.json", "runs/swingup-fnn/evaluation.json"}
    assert _cells(tmp_path / "jobs2") == one
    assert _cells(tmp_path / "ray") == one
    for name in ("jobs1", "jobs2", "ray"):  # the partial files were merged and removed
        assert not list((tmp_path / name).rglob("evaluation.partial.json"))


@pytest.mark.slow
def test_local_ray_runs_pieces_and_retries_a_killed_worker(tmp_path, ray_pieces):
    results: list = []
    pieces = [Piece("first", value, (1,), finish=_collect(results)),
              Piece("killed once", dies_once, (str(tmp_path / "marker"), 2),
                    finish=_collect(results)),
              Piece("raises", raises)]
    lines: list[str] = []
    with pytest.raises(PieceFailures) as info:
        execute(pieces, make_backend(ray="local"), lines.append)
    assert (tmp_path / "marker").exists() and sorted(results) == [1, 2]
    assert info.value.failures == {"raises": "ValueError: bad piece input 42"}
    done = [line for line in lines if line.startswith("done ")]
    assert len(done) == 2 and all(" on " in line for line in done)


# ---------------------------------------------------------------- a killed driver
@pytest.mark.slow
def test_a_killed_driver_reruns_only_unfinished_pieces(tmp_path):
    out = tmp_path / "repro"
    args = [sys.executable, "-m", "octoolbox_cli.main", "reproduce", "--preset", "smoke", "--tasks",
            "swingup", "--policies", "fnn", "--trials", "2", "--iterations", "1",
            "--set", "dagger.episodes=4", "--quiet", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    driver = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, env=env, cwd=ROOT)
    first: list[str] = []
    for line in driver.stdout:
        first.append(line.strip())
        if sum(x.startswith("done ") for x in first) == 3:  # the training and two cells
            driver.kill()
            break
    driver.wait(timeout=60)
    assert driver.returncode == -signal.SIGKILL
    assert not (out / "report").exists()
    again = subprocess.run(args, capture_output=True, text=True, env=env, cwd=ROOT,
                           timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    second = again.stdout.splitlines()

    def done(lines):
        return {x.split(":")[0].split("  (")[0] for x in lines if x.startswith("done ")}

    assert done(first) and not done(first) & done(second), (first, second)
    assert "done train swingup-fnn" in done(first)
    assert any(x.endswith("had finished earlier and were skipped") for x in second)
    assert (out / "report" / "report.md").exists()
    cells = json.loads((out / "runs" / "swingup-fnn" / "evaluation.json").read_text())
    assert len(cells["cells"]) == 4 and len(cells["sweep"]["cells"]) == 11


# ---------------------------------------------------------------- the CLI
def test_evaluate_with_two_workers_gives_the_numbers_of_one(tmp_path):
    run = ROOT / "results" / "reproduction" / "runs" / "swingup-fnn"  # a committed run
    base = ["evaluate", str(run), "--perturb", "baseline,M+0.2", "--sweep",
            "pole_length=0.5:0.6:0.1", "--trials", "4", "--json", "--quiet"]
    runner = CliRunner()
    one = runner.invoke(main, [*base, "--out", str(tmp_path / "one")])
    two = runner.invoke(main, [*base, "--out", str(tmp_path / "two"), "--jobs", "2"])
    assert one.exit_code == 0 and two.exit_code == 0, one.output + two.output
    a, b = json.loads(one.stdout), json.loads(two.stdout)
    assert [c["label"] for c in a["cells"]] == ["baseline", "M+0.2"]
    assert a["cells"] == b["cells"] and a["sweep"] == b["sweep"]
    assert not (tmp_path / "two" / "evaluation.partial.json").exists()


def test_bad_executor_options_exit_2_with_a_clear_message(tmp_path):
    runner = CliRunner()
    zero = runner.invoke(main, ["reproduce", "--jobs", "0", "--out", str(tmp_path)])
    assert zero.exit_code == 2 and "'--jobs'" in zero.output and "0" in zero.output
    relative = runner.invoke(main, ["reproduce", "--ray", "auto", "--out", "rel/out"])
    assert relative.exit_code == 2 and "'rel/out' is relative" in relative.output
    assert "every node" in relative.output and "Traceback" not in relative.output
    evaluate = runner.invoke(main, ["evaluate", "--expert", "--plant", "cartpole", "--ray",
                                    "auto", "--out", "rel/out"])
    assert evaluate.exit_code == 2 and "is relative" in evaluate.output
    assert "every node" in runner.invoke(main, ["reproduce", "--help"]).output
    both = runner.invoke(main, ["reproduce", "--ray", "local", "--jobs", "2"])
    assert both.exit_code == 2 and "drop --jobs" in both.output
    if importlib.util.find_spec("ray") is not None:  # nothing listens on port 9 here
        dead = runner.invoke(main, ["evaluate", "--expert", "--plant", "cartpole", "--ray",
                                    "ray://127.0.0.1:9", "--out", str(tmp_path / "e")])
        assert dead.exit_code == 2 and "cannot reach" in dead.output, dead.output
        assert "Traceback" not in dead.output


# run with ray hidden (the without_module fixture)
NO_RAY = r'''
import sys
from click.testing import CliRunner
from octoolbox_cli.main import main

result = CliRunner().invoke(main, ["reproduce", "--ray", "local", "--out", sys.argv[1]])
print(result.exit_code)
print(result.output)
# everything else runs as before
result = CliRunner().invoke(main, ["evaluate", "--expert", "--plant", "cartpole", "--perturb",
                                   "baseline", "--trials", "1", "--quiet", "--out", sys.argv[2]])
print(result.exit_code)
print("ray" in sys.modules)
'''


def test_ray_without_the_cluster_extra_names_it(tmp_path, without_module):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    code = without_module("ray", NO_RAY)
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out"),
                             str(tmp_path / "ev")], capture_output=True, text=True, env=env,
                            cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    code, *output, evaluated, loaded = result.stdout.strip().splitlines()
    assert code == "2", result.stdout
    assert "pip install 'octoolbox[cluster]'" in "\n".join(output)
    assert "Traceback" not in result.stdout
    assert not (tmp_path / "out").exists()  # refused before anything ran
    assert evaluated == "0" and (tmp_path / "ev" / "evaluation.json").exists()
    assert loaded == "False"
