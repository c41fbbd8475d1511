"""PI-Net test-time planning: one control step for B trials at K samples and U iterations.

The gradient-free rollout in blocks of rows (octoolbox_learn.policies.pinet.rollout_costs, the
default)
against the same rollout as one block of all B*K rows (what test-time planning did before),
in one run, float32 and bfloat16; prints ms per control step and the ratio.

    python bench/pinet_plan.py --trials 128 --samples 2000 --iterations 2
"""

from __future__ import annotations

import argparse
import statistics
import time
from unittest import mock

import torch

import octoolbox_learn.policies.pinet as pinet
from octoolbox_learn.policies import PlannerConfig, PolicyConfig, PolicySpec, build_policy


def step_ms(policy, x, U, repeats: int, block: int) -> float:
    times = []
    with torch.no_grad(), mock.patch.object(pinet, "ROLLOUT_BLOCK", block):
        gen = torch.Generator().manual_seed(0)
        for _ in range(repeats + 1):
            start = time.perf_counter()
            policy(x, U, generator=gen)
            times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times[1:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--trials", type=int, default=128)
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    spec = PolicySpec(nx=12, nu=4, horizon=20, u_min=(0.0,) * 4, u_max=(4.905,) * 4)
    B = args.trials
    print(f"PI-Net quadcopter planner, B={B} trials, K={args.samples}, U={args.iterations}, "
          f"H=20, hidden 64, one thread; block {pinet.ROLLOUT_BLOCK} rows")
    for dtype in ("float32", "bfloat16"):
        config = PolicyConfig("pinet", planner=PlannerConfig(
            samples=args.samples, iterations=args.iterations, noise_std=0.25, dtype=dtype))
        policy = build_policy(spec, config, seed=0).eval()
        x, U = torch.randn(B, 12), torch.full((B, 20, 4), 2.45)
        blocked = step_ms(policy, x, U, args.repeats, pinet.ROLLOUT_BLOCK)
        whole = step_ms(policy, x, U, args.repeats, B * args.samples)
        print(f"{dtype:>9}: blocks {blocked:8.0f} ms/step   one block {whole:8.0f} ms/step   "
              f"ratio {whole / blocked:4.2f}x   (750-step cell: {blocked * 750 / 6e4:.1f} min)")


if __name__ == "__main__":
    main()
