"""A trained PI-Net run at other test-time planner settings, cell by cell.

The policy's weights are unchanged; only the planner's temperature ``lambda``, its sampling
noise [input units], ``K`` and ``U`` are set for the test. ``octool evaluate RUN --samples K
--iterations U`` covers K and U; this script also varies lambda and the noise, which a user
would not change after training (docs/reproduction.md, "PI-Net's test-time settings").

    python bench/pinet_test_time.py results/reproduction/runs/circle-pinet --iterations 1 2 3 \\
        --perturb m+0.3,x0+0.5 --trials 32 --seed 1
    python bench/pinet_test_time.py RUN --temperature 0.3 1 3 --perturb baseline --trials 16
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
import time
from pathlib import Path

import torch

from octoolbox.protocol.evaluation import evaluate
from octoolbox.protocol.perturbations import parse_perturbations
from octoolbox_learn.controllers import PolicyController
from octoolbox_learn.experiments.sources import run_source


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run", type=Path, help="PI-Net run directory (config.json, policy.pt)")
    ap.add_argument("--temperature", type=float, nargs="+", default=[None])
    ap.add_argument("--noise-std", type=float, nargs="+", default=[None],
                    help="planner noise [input units]; default: the run's")
    ap.add_argument("--samples", type=int, nargs="+", default=[None], help="K; default: the run's")
    ap.add_argument("--iterations", type=int, nargs="+", default=[None],
                    help="U; default: the run's")
    ap.add_argument("--perturb", default="baseline,m+0.3")
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--seed", type=int, default=1,
                    help="trial seed (default 1: settings are chosen on seed 1, Table 1 is seed 0)")
    args = ap.parse_args()
    torch.set_num_threads(1)

    task, make, _ = run_source(args.run)
    policy = make(1).policy
    if policy.config.name != "pinet":
        sys.exit(f"{args.run} is a {policy.config.name!r} run; this script is for PI-Net runs")
    trained = policy.config
    perturbations = parse_perturbations(args.perturb, task)
    print(f"{args.run}: trained at lambda {trained.temperature}, noise {trained.noise_std} N, "
          f"K {trained.samples}, U {trained.iterations}; {args.trials} trials, seed {args.seed}")
    print(f"{'lambda':>7} {'noise':>6} {'K':>5} {'U':>3}  {'cell':<12} {'success':>8} "
          f"{'cost':>7} {'s':>6}")
    for lam, noise, K, U in itertools.product(args.temperature, args.noise_std, args.samples,
                                             args.iterations):
        changes = {k: v for k, v in (("temperature", lam), ("noise_std", noise)) if v is not None}
        policy.config = dataclasses.replace(trained, **changes)
        for pert in perturbations:
            start = time.perf_counter()
            controller = PolicyController(policy, samples=K, iterations=U, task=task)
            cell = evaluate(task, controller, pert, trials=args.trials, seed=args.seed)
            print(f"{policy.config.temperature:7.2f} {policy.config.noise_std:6.2f} "
                  f"{K or trained.samples:5d} {U or trained.iterations:3d}  {pert.label:<12} "
                  f"{cell.success_percent:7.1f}% {cell.cost_mean:7.1f} "
                  f"{time.perf_counter() - start:6.0f}", flush=True)


if __name__ == "__main__":
    main()
