"""Benchmark: the vector environment against gymnasium's SyncVectorEnv of the same env.

Run with ``python bench/envs.py`` (about a minute). For each registered id, builds
``gym.make_vec(id, N, vectorization_mode="vector_entry_point")`` (one lowered numpy
call steps all N copies) and ``gym.make_vec(id, N, vectorization_mode="sync")`` (N
single environments stepped one after another, each through CasADi), resets both with
the same seed, steps both with the same uniformly random actions, checks that their
first observations agree, and prints the median time per vector step over
several repeats and the ratio.
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np

from octoolbox.envs import ENV_IDS

CHECKED_STEPS = 10


def time_steps(env, actions: np.ndarray, seed: int) -> tuple[float, np.ndarray]:
    """Seconds per step over ``actions (T, N, nu)``, and the first steps' observations."""
    env.reset(seed=seed)
    first = []
    start = time.perf_counter()
    for k, a in enumerate(actions):
        obs, *_ = env.step(a)
        if k < CHECKED_STEPS:
            first.append(obs)
    return (time.perf_counter() - start) / len(actions), np.array(first)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=200, help="steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    n = args.num_envs
    print(f"N = {n} copies, {args.steps} steps x {args.repeats} repeats, median ms per step")
    print(f"{'environment':34s} {'sync':>8s} {'vector':>8s} {'ratio':>6s}")
    worst = np.inf
    for env_id in ENV_IDS:
        vector = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point")
        sync = gym.make_vec(env_id, n, vectorization_mode="sync")
        space = vector.single_action_space
        rng = np.random.default_rng(0)
        actions = rng.uniform(space.low, space.high, (args.steps, n, space.shape[0]))
        times = {"sync": [], "vector": []}
        for r in range(args.repeats):
            t_sync, obs_s = time_steps(sync, actions, seed=r)
            t_vec, obs_v = time_steps(vector, actions, seed=r)
            if not np.allclose(obs_s, obs_v, rtol=1e-9, atol=1e-9):
                raise SystemExit(f"{env_id}: vector and sync environments disagree")
            times["sync"].append(t_sync)
            times["vector"].append(t_vec)
        ms = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
        ratio = ms["sync"] / ms["vector"]
        worst = min(worst, ratio)
        print(f"{env_id:34s} {ms['sync']:8.2f} {ms['vector']:8.3f} {ratio:6.1f}")
    print(f"smallest ratio: {worst:.1f}x (target >= 10x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
