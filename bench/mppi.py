"""MPPI per-command time: octoolbox's MPPI against pytorch-mppi on the cart-pole swing-up.

Both controllers solve the same problem: K samples, H = 20, the same lambda
and noise, the same dynamics (our RK4 cart-pole lowered to torch, wrapped as
pytorch-mppi's ``dynamics``) and our swing-up cost (its running cost, and
its terminal cost as pytorch-mppi's ``terminal_state_cost``), float32 on CPU.

Cases (``--cases``):

- ``single``: one controller, per-command time for each ``--samples`` K;
- ``batch``: ``--experts`` E controllers x K = ``--batch-samples`` stepped at
  once (one ``BatchMPC`` call, ``MPPI.controller()``) against pytorch-mppi looped E times;
- ``compile``: our ``compile=True`` path and pytorch-mppi's ``MPPI.compile()``
  (torch.compile; each first call compiles for about a minute).

Our single and batch cases run with each ``--rollouts`` backend (``c``: the
compiled SIMD rollout, the default where a C compiler is found; ``numpy``: the
lowered numpy code), against the same pytorch-mppi measurement.

Every case runs at each ``--threads`` setting (``torch.set_num_threads``).
Times are medians over ``--repeats`` commands after warm-up calls; the
ratio is pytorch-mppi's time over ours. Example::

    .venv/bin/python bench/mppi.py --cases single,batch --threads 1,2
    .venv/bin/python bench/mppi.py --samples 4000 --batch-samples 4000 --threads 1
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
import torch

from octoolbox.controllers import MPC
from octoolbox.controllers.mppi import MPPI, MPPIConfig
from octoolbox.lowering import lower
from octoolbox.protocol.tasks import make_task

HORIZON = 20


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


class Problem:
    """The shared cart-pole problem, in both controllers' terms."""

    def __init__(self, temperature: float, noise_std: float) -> None:
        self.task = make_task("cartpole")
        self.model = self.task.model()
        self.temperature = temperature
        self.noise_std = noise_std
        step = self.model.batch("torch")
        running = lower(self.task.cost.running, "torch")
        terminal = lower(self.task.cost.terminal, "torch")
        p = torch.as_tensor(self.model.p, dtype=torch.float32)
        self.dynamics = lambda x, u: step(x, u, p)[0]
        self.running_cost = lambda x, u: running(x, u, None)[0].reshape(-1)

        def terminal_cost(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            # pytorch-mppi passes states (M, K, T, nx); the cost of the last state
            last = states[..., -1, :]
            return terminal(last.reshape(-1, last.shape[-1]), None)[0].reshape(last.shape[:-1])

        self.terminal_cost = terminal_cost
        rng = np.random.default_rng(0)
        self.X0, _ = self.task.sample_initial_states(64, rng)

    def ours(
        self, samples: int, batch: int = 1, compile: bool = False, rollout: str = "auto"
    ) -> MPPI:
        config = MPPIConfig(
            samples=samples,
            temperature=self.temperature,
            noise_std=self.noise_std,
            compile=compile,
            rollout="torch" if compile else rollout,
        )
        return MPPI(self.model, self.task.cost, HORIZON, config, batch=batch, seed=0)

    def theirs(self, samples: int):
        from pytorch_mppi import MPPI as TorchMPPI

        return TorchMPPI(
            self.dynamics,
            self.running_cost,
            4,
            torch.tensor([[self.noise_std**2]], dtype=torch.float32),
            num_samples=samples,
            horizon=HORIZON,
            lambda_=self.temperature,  # pytorch-mppi's name
            terminal_state_cost=self.terminal_cost,
            u_min=torch.tensor([-20.0]),
            u_max=torch.tensor([20.0]),
        )


def single_case(
    prob: Problem, samples: int, repeats: int, compile: bool, rollouts: list[str]
) -> tuple[dict[str, float], float]:
    x = prob.X0[0]
    ours = {}
    for rollout in rollouts:
        mpc = MPC(prob.ours(samples, compile=compile, rollout=rollout))
        ours[rollout] = median_time(lambda mpc=mpc: mpc(x, 0.0), repeats)
    theirs_ctrl = prob.theirs(samples)
    if compile:
        theirs_ctrl.compile()
    xt = torch.as_tensor(x, dtype=torch.float32)
    theirs = median_time(lambda: theirs_ctrl.command(xt), repeats)
    return ours, theirs


def batch_case(
    prob: Problem, experts: int, samples: int, repeats: int, compile: bool, rollouts: list[str]
) -> tuple[dict[str, float], float]:
    X = np.resize(prob.X0, (experts, 4))
    t = np.zeros(experts)
    ours = {}
    for rollout in rollouts:
        ctrl = prob.ours(samples, batch=experts, compile=compile, rollout=rollout).controller()
        ours[rollout] = median_time(lambda ctrl=ctrl: ctrl(X, t), repeats, warmup=2)
    controllers = [prob.theirs(samples) for _ in range(experts)]
    if compile:
        for c in controllers:
            c.compile()
    Xt = torch.as_tensor(X, dtype=torch.float32)

    def loop() -> None:
        for c, x in zip(controllers, Xt, strict=True):
            c.command(x)

    theirs = median_time(loop, max(1, repeats // 2), warmup=1)
    return ours, theirs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", default="single,batch", help="single,batch,compile")
    parser.add_argument("--samples", default="100,1000,4000", help="K list for 'single'")
    parser.add_argument("--experts", type=int, default=64)
    parser.add_argument("--batch-samples", type=int, default=1000)
    parser.add_argument("--threads", default="1,2", help="torch intra-op thread settings")
    parser.add_argument("--rollouts", default="c,numpy", help="our rollout backends: c,numpy")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--lambda", dest="temperature", type=float, default=1.0,
                        help="MPPI temperature lambda")
    parser.add_argument("--noise-std", type=float, default=3.0)
    args = parser.parse_args(argv)
    cases = {c.strip() for c in args.cases.split(",") if c.strip()}
    unknown = cases - {"single", "batch", "compile"}
    if unknown:
        parser.error(f"unknown cases {sorted(unknown)}; allowed: single, batch, compile")
    try:
        from importlib.metadata import version

        import pytorch_mppi  # noqa: F401

        theirs_version = version("pytorch-mppi")
    except ImportError:
        print(
            "pytorch-mppi is not installed; skipping (pip install --no-deps pytorch-mppi "
            "arm-pytorch-utilities pytorch-seed)"
        )
        return 0
    rollouts = [r.strip() for r in args.rollouts.split(",") if r.strip()]
    prob = Problem(args.temperature, args.noise_std)
    ks = [int(k) for k in args.samples.split(",")]
    print(
        f"torch {torch.__version__}, pytorch-mppi {theirs_version},"
        f" float32 CPU, H={HORIZON}, lambda={args.temperature}, noise std={args.noise_std} N"
    )
    header = (
        f"{'threads':>7} {'case':<42} {'octoolbox ms':>13} {'pytorch-mppi ms':>16} {'ratio':>7}"
    )
    print(header)
    print("-" * len(header))
    for threads in [int(t) for t in args.threads.split(",")]:
        torch.set_num_threads(threads)
        rows: list[tuple[str, float, float]] = []
        for compile in [False, True] if "compile" in cases else [False]:
            tag = " compiled" if compile else ""
            if "single" in cases or compile:
                for k in ks if not compile else [1000]:
                    ours, theirs = single_case(
                        prob, k, args.repeats, compile, ["torch"] if compile else rollouts
                    )
                    for rollout, t in ours.items():
                        rows.append((f"single K={k}{tag} [{rollout}]", t, theirs))
                        _print_row(threads, *rows[-1])
            if "batch" in cases:
                ours, theirs = batch_case(
                    prob,
                    args.experts,
                    args.batch_samples,
                    max(3, args.repeats // 5),
                    compile,
                    ["torch"] if compile else rollouts,
                )
                for rollout, t in ours.items():
                    name = f"{args.experts} experts x K={args.batch_samples}{tag} [{rollout}]"
                    rows.append((name, t, theirs))
                    _print_row(threads, *rows[-1])
    return 0


def _print_row(threads: int, name: str, ours: float, theirs: float) -> None:
    ratio = theirs / ours
    print(f"{threads:>7} {name:<42} {ours * 1e3:>13.2f} {theirs * 1e3:>16.2f} {ratio:>6.1f}x")
    sys.stdout.flush()


if __name__ == "__main__":
    raise SystemExit(main())
