"""PI-Net training-step time and peak memory versus planning iterations ``U``.

Usage::

    python bench/pinet.py [--batch 64] [--samples 100] [--horizon 20] [--iterations 1 10 50]
                          [--dtypes float32 bfloat16] [--naive] [--steps 15]
                          [--threads 1 2] [--busy]

For each ``U`` a fresh subprocess builds the cart-pole PI-Net (64 + 64
units) with the given ``rollout_dtype``, runs two warm-up steps, then times
``--steps`` training steps (forward, backward, Adam) one by one at
``torch.set_num_threads(1)`` and reports the median (and the fastest). The
naive eager reference (``--naive``: an ``nn.RNNCell`` and an ``nn.Sequential``
called per horizon step, autograd through everything, float32) is timed the
same way. ``--threads 1 2`` also times U = 1 with two intra-op threads;
``--busy`` runs a one-thread matrix-product loop in another process meanwhile
(what a second training job on a 2-core machine does).

Memory: the peak resident set size of the subprocess (``ru_maxrss``) minus
the resident size just before the first (warm-up) step, i.e. the extra
memory a training step needs (activations kept for backward, gradients,
temporaries), as the operating system sees it. ``tracemalloc`` cannot see
torch's allocations; on CUDA, ``torch.cuda.max_memory_allocated`` is used.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def measure(batch: int, samples: int, horizon: int, iterations: int, steps: int,
            naive: bool, device: str, dtype: str = "float32", threads: int = 1) -> dict:
    import torch

    from octoolbox_learn.policies import PlannerConfig, PolicyConfig, PolicySpec, build_policy

    torch.set_num_threads(threads)
    spec = PolicySpec(4, 1, horizon, (-20.0,), (20.0,))
    planner = PlannerConfig(samples=samples, iterations=iterations, dtype=dtype)
    net = build_policy(spec, PolicyConfig("pinet", planner=planner), seed=0).to(device)
    x = torch.randn(batch, 4, device=device)
    U = torch.randn(batch, horizon, 1, device=device)
    T = torch.randn(batch, horizon, 1, device=device)
    if naive:
        from octoolbox.controllers.path_integral import mppi_update

        cell = torch.nn.RNNCell(1, 64).to(device)
        cost = torch.nn.Sequential(torch.nn.Linear(65, 64), torch.nn.Tanh(),
                                   torch.nn.Linear(64, 1)).to(device)
        params = [*cell.parameters(), *cost.parameters()]

        def loss_fn():
            Un = U
            for _ in range(iterations):
                eps = torch.randn(batch, samples, horizon, 1, device=device) * 0.5
                V = (Un[:, None] + eps).reshape(batch * samples, horizon, 1)
                h = torch.nn.functional.pad(x, (0, 60)).repeat_interleave(samples, 0)
                S = 0
                for j in range(horizon):
                    h = cell(V[:, j], h)
                    S = S + cost(torch.cat([h, V[:, j]], 1))
                Un = mppi_update(Un, eps, S.view(batch, samples), 1.0)
            return ((Un - T) ** 2).mean()
    else:
        params = list(net.parameters())

        def loss_fn():
            return net.loss({"x": x, "U": U, "target": T})

    opt = torch.optim.Adam(params, lr=1e-3)

    def step():
        opt.zero_grad(set_to_none=True)
        loss_fn().backward()
        opt.step()

    cuda = device.startswith("cuda")
    # The baseline is taken before the first step: ru_maxrss is a lifetime high-water mark,
    # so a baseline after warm-up would hide the step's own memory.
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    else:
        base = _rss_mb()
    step()
    step()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        if cuda:
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    ms = statistics.median(times) * 1e3
    if cuda:
        peak = (torch.cuda.max_memory_allocated() - base) / 2**20
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base
    return {"U": iterations, "naive": naive, "rollout_dtype": None if naive else dtype,
            "threads": threads, "batch": batch, "K": samples, "H": horizon,
            "ms_per_step": round(ms, 1), "ms_min": round(min(times) * 1e3, 1),
            "peak_extra_MB": round(peak, 1), "device": device}


_BUSY = ("import torch\ntorch.set_num_threads(1)\na = torch.randn(512, 512)\n"
         "while True:\n    a @ a\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 10, 50])
    ap.add_argument("--steps", type=int, default=15, help="timed steps (median reported)")
    ap.add_argument("--dtypes", nargs="+", default=["float32", "bfloat16"],
                    choices=["float32", "bfloat16"], help="PI-Net rollout_dtype values")
    ap.add_argument("--naive", action="store_true", help="also time the naive reference (U=1)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1],
                    help="torch intra-op thread counts to time (U=1 only for counts > 1)")
    ap.add_argument("--busy", action="store_true",
                    help="run a competing one-thread matrix-product loop in another process")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(**json.loads(args.child))))
        return
    runs = [(u, False, dt, 1) for dt in args.dtypes for u in args.iterations]
    runs += [(1, False, dt, t) for dt in args.dtypes for t in args.threads if t != 1]
    runs += [(1, True, "float32", 1)] if args.naive else []
    busy = subprocess.Popen([sys.executable, "-c", _BUSY]) if args.busy else None
    results = []
    try:
        for u, naive, dtype, threads in runs:
            spec = dict(batch=args.batch, samples=args.samples, horizon=args.horizon,
                        iterations=u, steps=max(1, args.steps if u < 10 else 2), naive=naive,
                        device=args.device, dtype=dtype, threads=threads)
            out = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)],
                                 capture_output=True, text=True, check=True)
            results.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(json.dumps(results[-1]), flush=True)
    finally:
        if busy is not None:
            busy.terminate()
    naive_ms = [r["ms_per_step"] for r in results if r["naive"]]
    for r in results:
        if naive_ms and not r["naive"] and r["U"] == 1 and r["threads"] == 1:
            print(f"U=1 {r['rollout_dtype']}: {r['ms_per_step']} ms per step, "
                  f"{naive_ms[0] / r['ms_per_step']:.2f}x the naive reference's speed")


if __name__ == "__main__":
    main()
