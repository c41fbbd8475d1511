"""Reach diagnostic of a trained PI-Net (or other sequence policy) run: learn/experiments/reach.py.

Collects DAgger records with the run's learner at each beta (the run's task, expert and
collection noise) and prints, per beta, the do-nothing loss, the policy's loss, its RMS move
against the expert's RMS gap [input units], both also over the first control alone
(move_1, gap_1), and PI-Net's effective sample size.

    python bench/pinet_reach.py results/reproduction/runs/circle-pinet --betas 1 0.35 0
    python bench/pinet_reach.py RUN --noise-std 0.05 0.5   # the same policy at other noises
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import time
from pathlib import Path

import torch

from octoolbox_learn.dagger import RunConfig
from octoolbox_learn.experiments.reach import collect_records, reach
from octoolbox_learn.policies import load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run", type=Path, help="run directory (config.json, policy.pt)")
    ap.add_argument("--betas", type=float, nargs="+", default=[1.0, 0.35, 0.0])
    ap.add_argument("--episodes", type=int, default=16, help="episodes collected per beta")
    ap.add_argument("--noise-std", type=float, nargs="*", default=None,
                    help="PI-Net planner noise(s) [input units] to measure the same policy at")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for name in ("config.json", "policy.pt"):
        if not (args.run / name).exists():
            ap.error(f"{str(args.run / name)!r} does not exist; pass a run directory")
    config = RunConfig.from_dict(json.loads((args.run / "config.json").read_text()))
    policy = load_policy(args.run / "policy.pt").eval()
    noises = args.noise_std or [None]
    print(f"{args.run}: {policy.config.name}, trained noise_std "
          f"{policy.config.noise_std} [input units], u_scale "
          f"{[round(float(s), 4) for s in policy.normalizer.u_scale]}")
    print(f"{'beta':>5} {'noise':>7} {'records':>7} {'do-nothing':>10} {'loss':>8} "
          f"{'move':>7} {'gap':>7} {'move_1':>7} {'gap_1':>7} {'ESS':>6} {'sec':>5}")
    rows = []
    for beta in args.betas:
        t0 = time.perf_counter()
        data = collect_records(config, policy, beta, args.episodes, args.seed)
        for noise in noises:
            p = policy
            if noise is not None:  # the same weights, another planner noise
                p = copy.copy(policy)
                p.config = dataclasses.replace(policy.config, noise_std=noise)
            r = reach(p, data, seed=args.seed)
            rows.append({"beta": beta, "noise_std": p.config.noise_std, **dataclasses.asdict(r)})
            ess = "-" if r.ess is None else f"{r.ess:6.1f}"
            print(f"{beta:5.2f} {p.config.noise_std or 0:7.3f} {r.records:7d} "
                  f"{r.do_nothing:10.3f} {r.loss:8.3f} {r.move:7.3f} {r.gap:7.3f} "
                  f"{r.first_move:7.3f} {r.first_gap:7.3f} {ess:>6} "
                  f"{time.perf_counter() - t0:5.0f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
