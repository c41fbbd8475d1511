"""Success rate of every DAgger iteration's checkpoint of a run (issue 10 diagnostic).

A run directory keeps each iteration's policy under ``policies/iter_NNN.pt`` (its
``policy.pt`` is the best on validation). This evaluates each checkpoint over the same
seeded trials of the given perturbations, to see whether a behaviour (e.g. recovering from
horizontal offsets) emerges, stalls or is lost as DAgger goes on; never use it to pick a
checkpoint for Table 1, which keeps the protocol's best-on-validation policy.

    python bench/iterations.py out/runs/circle-mpc-fnn --perturb x0xy+0.5,x0z+0.5 --trials 64
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from octoolbox.protocol.perturbations import parse_perturbations
from octoolbox_learn.controllers import PolicyController
from octoolbox_learn.experiments.sources import evaluate_source, run_source
from octoolbox_learn.policies import load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run directory (octool imitate --out)")
    ap.add_argument("--perturb", default="x0+0.5", help="comma-separated perturbations")
    ap.add_argument("--trials", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    task, _, source = run_source(args.run)
    perturbations = parse_perturbations(args.perturb, task.plant)
    checkpoints = sorted((args.run / "policies").glob("iter_*.pt"))
    if not checkpoints:
        sys.exit(f"{str(args.run)!r} has no policies/iter_*.pt checkpoints")
    for path in checkpoints:
        policy = load_policy(path)
        result = evaluate_source(task, lambda n, p=policy: PolicyController(p, task=task), source,
                                 perturbations, args.trials, args.seed)
        cells = "  ".join(f"{c['label']} {100 * c['success_rate']:5.1f} %" for c in result["cells"])
        print(f"{path.stem}  {cells}", flush=True)


if __name__ == "__main__":
    main()
