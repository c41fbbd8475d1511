"""How trained quadcopter policies fail from offset initial positions (issue 10 diagnostic).

For each run and each offset family (``x0+R`` on the sphere, ``x0xy+R`` horizontal, ``x0z+R``
vertical; the same draws), prints the success rate and, separately for the successful and the
failed trials, the median over trials of the largest ``|yaw|`` and the largest
``|roll|, |pitch|`` in the first second [rad]. A failure without an attitude excursion is a
slow recovery (the tracking cost passes the threshold); one with a large excursion is a flip.

    python bench/x0_recovery.py results/reproduction/runs/circle-mpc-fnn \\
        results/reproduction/runs/circle-fnn --trials 32 --seed 1
    python bench/x0_recovery.py RUN --settle 10   # warm start settled at the first state

``--settle N`` replaces a sequence policy's first warm start (the fitted mean control) by ``N``
applications of the policy to its own output at the episode's first state.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from octoolbox.protocol.evaluation import run_trials, score
from octoolbox.protocol.perturbations import parse_perturbations
from octoolbox_learn.controllers import PolicyController
from octoolbox_learn.experiments.sources import run_source


def _median(values: np.ndarray, mask: np.ndarray) -> str:
    return f"{np.median(values[mask]):.2f}" if mask.any() else "-"


class SettledStart(PolicyController):
    """A sequence policy whose first warm start is settled by ``settle`` self-applications."""

    def __init__(self, policy, settle: int) -> None:
        super().__init__(policy)
        self.settle = int(settle)

    def first_warm_start(self, X):
        U = super().first_warm_start(X)
        for _ in range(self.settle):
            U = self.solve(X, U.astype(np.float32), None)
        return U


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+", help="quadcopter run directories")
    ap.add_argument("--radius", type=float, default=0.5, help="offset radius [m]")
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--settle", type=int, default=0,
                    help="self-applications of a sequence policy at the first state")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"settle {args.settle}")
    print(f"{'run':<16} {'offset':<10} {'success':>8}  yaw@1s ok/failed  roll,pitch@1s ok/failed")
    for run in args.runs:
        task, make, _ = run_source(run)
        names = task.plant.state_names
        yaw, attitude = names.index("yaw"), [names.index("roll"), names.index("pitch")]
        steps = int(round(1.0 / task.dt))
        for family in ("x0", "x0xy", "x0z"):
            pert = parse_perturbations(f"{family}+{args.radius}", task)[0]
            controller = make(args.trials)
            if args.settle:
                controller = SettledStart(controller.policy, args.settle)
            batch = run_trials(task, controller, pert, args.trials, args.seed)
            cell = score(task, batch, pert.label)
            first = batch.states[:, : steps + 1]
            max_yaw = np.nanmax(np.abs(first[..., yaw]), 1)
            max_att = np.nanmax(np.abs(first[..., attitude]), (1, 2))
            ok = np.array([task.success(c) for c in cell.costs])
            print(f"{run.name:<16} {pert.label:<10} {cell.success_percent:7.1f}%  "
                  f"{_median(max_yaw, ok):>6} / {_median(max_yaw, ~ok):<6}     "
                  f"{_median(max_att, ok):>6} / {_median(max_att, ~ok):<6}", flush=True)


if __name__ == "__main__":
    main()
