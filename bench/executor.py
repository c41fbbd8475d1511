"""The smoke reproduction on one process, on two local workers and on a local Ray cluster.

Each configuration runs ``octool reproduce --preset smoke`` as a fresh command into its own
temporary directory (nothing cached from the others but the compiled-kernel disk cache,
which a first warm-up run fills), prints its wall time and its speed-up over ``--jobs 1``,
and checks that every ``evaluation.json`` has the same cells. Run it alone on the machine::

    flock /tmp/bench.lock python bench/executor.py                 # the whole reproduction
    python bench/executor.py --tasks swingup --policies fnn,rnn    # a smaller check
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def reproduce(out: Path, args: argparse.Namespace, executor: list[str]) -> float:
    """Wall time [s] of one ``octool reproduce`` command into ``out``."""
    command = [sys.executable, "-m", "octoolbox_cli.main", "reproduce", "--preset", "smoke",
               "--trials", str(args.trials), "--tasks", args.tasks, "--policies", args.policies,
               "--quiet", "--out", str(out), *executor]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode:
        sys.exit(f"{' '.join(command)} failed:\n{done.stdout[-3000:]}{done.stderr[-3000:]}")
    return seconds


def cells(out: Path) -> dict:
    """Every evaluation file's cells and sweep under ``out``."""
    found = {}
    for path in sorted(out.rglob("evaluation.json")):
        data = json.loads(path.read_text())
        found[str(path.relative_to(out))] = (data["cells"], data.get("sweep"))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--tasks", default="circle,fig8,swingup")
    parser.add_argument("--policies", default="pinet,mpc-rnn,mpc-fnn,rnn,fnn")
    parser.add_argument("--no-ray", action="store_true", help="Skip --ray local.")
    parser.add_argument("--no-warmup", action="store_true",
                        help="Skip the warm-up run (FNN only, 1 trial) that fills the "
                             "compiled-kernel cache, so --jobs 1 does not pay for compiling.")
    args = parser.parse_args()
    configs = [("--jobs 1", ["--jobs", "1"]), ("--jobs 2", ["--jobs", "2"])]
    try:
        import ray  # noqa: F401

        if not args.no_ray:
            configs.append(("--ray local", ["--ray", "local"]))
    except ImportError:
        print("ray is not installed (pip install 'octoolbox[cluster]'): --ray local skipped")
    with tempfile.TemporaryDirectory(prefix="bench-executor-") as tmp:
        if not args.no_warmup:  # the experts' and plants' kernels, compiled into the disk cache
            warm = argparse.Namespace(**{**vars(args), "trials": 1, "policies": "fnn"})
            print(f"warm-up: {reproduce(Path(tmp) / 'warmup', warm, ['--jobs', '2']):.1f} s")
        times, results = {}, {}
        for label, executor in configs:
            out = Path(tmp) / label.strip("-").replace(" ", "")
            load = os.getloadavg()[0]
            times[label] = reproduce(out, args, executor)
            results[label] = cells(out)
            print(f"{label:<12} {times[label]:7.1f} s  "
                  f"speed-up {times['--jobs 1'] / times[label]:.2f}x  "
                  f"(1-min load average {load:.1f} before, {os.getloadavg()[0]:.1f} after)",
                  flush=True)
    same = all(r == results["--jobs 1"] for r in results.values())
    print(f"{os.cpu_count()} cores; identical evaluations: {same}")
    if not same:
        sys.exit("the evaluations differ between executors")


if __name__ == "__main__":
    main()
