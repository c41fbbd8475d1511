"""Benchmark: batched cart-pole RK4 steps, CasADi Function.map vs octoolbox.lowering.

Run with ``python bench/lowering.py``.  Evaluates N = 64,000 RK4 steps
(dt = 0.05, random states and inputs, parameters shared by all samples) with

* ``F.map(N)`` (serial, p repeated per sample), the serial map with p shared
  (``reduce_in``), and ``F.map(N, "thread", 2)``,
* ``lower(F)`` (numpy, float64),
* ``lower(F, "torch")`` in float64 and float32 on CPU, single-threaded,
* ``lower(F, "c")`` (compiled SIMD C, preallocated output) in float64 and float32,
  one thread and two OpenMP threads,

and prints the median wall time over several repeats, the ratios to the serial
``Function.map`` and to the map with shared ``p``, and steps per second.
Takes well under a minute.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import casadi as ca
import numpy as np

from octoolbox.lowering import lower

N = 64_000
DT = 0.05
REPEATS = 7


def cartpole_rk4(dt: float = DT) -> ca.Function:
    """Cart-pole RK4 step F(x[4], u, p[5]) -> x_next[4] as an SX Function."""
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 5)
    M, m, length, g, b = (p[i] for i in range(5))

    def f(s: ca.SX) -> ca.SX:
        th, xd, thd = s[1], s[2], s[3]
        sn, cs = ca.sin(th), ca.cos(th)
        xdd = (u - b * xd + m * length * thd**2 * sn - m * g * sn * cs) / (M + m * sn**2)
        thdd = (g * sn - cs * xdd) / length
        return ca.vertcat(xd, thd, xdd, thdd)

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("cartpole_rk4", [x, u, p], [xn], ["x", "u", "p"], ["xnext"])


def timeit(fn: Callable[[], object], repeats: int = REPEATS) -> tuple[float, object]:
    out = fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), out


def main() -> None:
    F = cartpole_rk4()
    rng = np.random.default_rng(0)
    X = rng.normal(size=(N, 4))
    U = rng.normal(size=(N,))
    P = np.array([1.0, 0.1, 0.5, 9.81, 0.05])
    print(f"cart-pole RK4 step (dt={DT}), {F.n_instructions()} SX instructions, N={N} samples")

    rows: list[tuple[str, float, float]] = []  # (label, ms, max abs error vs map)

    # (a) CasADi Function.map: inputs horizontally stacked (one column per sample)
    Xc, Uc = np.ascontiguousarray(X.T), U[None, :]
    Pc = np.repeat(P[:, None], N, axis=1)  # plain map: p repeated for every sample
    Fmap = F.map(N)
    t_map, ref = timeit(lambda: Fmap(Xc, Uc, Pc))
    ref = np.asarray(ref).T
    rows.append(("F.map(N)", t_map, 0.0))

    Fred = F.map("map_shared_p", "serial", N, [2], [])  # p not mapped (shared)
    t, out = timeit(lambda: Fred(Xc, Uc, P))
    rows.append(("F.map(N), p shared", t, float(np.max(np.abs(np.asarray(out).T - ref)))))

    Fthr = F.map(N, "thread", 2)
    t, out = timeit(lambda: Fthr(Xc, Uc, Pc))
    rows.append(('F.map(N, "thread", 2)', t, float(np.max(np.abs(np.asarray(out).T - ref)))))

    # (b) lowered numpy
    bf = lower(F, "numpy")
    t, out = timeit(lambda: bf(X, U, P)[0])
    rows.append(("lower(F) numpy float64", t, float(np.max(np.abs(out - ref)))))

    # (c) lowered torch, single-threaded CPU
    try:
        import torch
    except ImportError:
        torch = None
    if torch is not None:
        torch.set_num_threads(1)
        bt = lower(F, "torch")
        for dtype, name in ((torch.float64, "float64"), (torch.float32, "float32")):
            Xt = torch.as_tensor(X, dtype=dtype)
            Ut = torch.as_tensor(U, dtype=dtype)
            Pt = torch.as_tensor(P, dtype=dtype)
            with torch.no_grad():
                t, out = timeit(lambda Xt=Xt, Ut=Ut, Pt=Pt: bt(Xt, Ut, Pt)[0])
            err = float(np.max(np.abs(out.double().numpy() - ref)))
            rows.append((f"lower(F, 'torch') {name}", t, err))
        print(f"torch {torch.__version__}, torch.get_num_threads() = {torch.get_num_threads()}")
    else:
        print("torch not installed: skipping torch rows")

    # (d) compiled SIMD C, preallocated outputs
    from octoolbox.lowering import native

    if native.available():
        bc = lower(F, "c")
        for dtype in (np.float64, np.float32):
            args = [a.astype(dtype) for a in (X, U, P)]
            out = (np.empty((N, 4), dtype),)
            for threads in (1, 2):
                t, got = timeit(
                    lambda a=args, o=out, n=threads: bc(*a, out=o, threads=n)[0], REPEATS * 3
                )
                err = float(np.max(np.abs(got.astype(float) - ref)))
                label = f"lower(F, 'c') {np.dtype(dtype).name}, {threads} thread"
                rows.append((label + ("s" if threads > 1 else ""), t, err))
    else:
        print("no C compiler: skipping the compiled rows")

    print(
        f"median of {REPEATS} repeats (after one warm-up call); casadi {ca.__version__}, "
        f"numpy {np.__version__}"
    )
    t_shared = rows[1][1]
    w = max(len(r[0]) for r in rows)
    print(
        f"{'method':<{w}}  {'time [ms]':>10}  {'steps/s':>9}  {'vs map':>7}  "
        f"{'vs map p shared':>15}  {'max|err|':>9}"
    )
    print("-" * (w + 62))
    for label, ms, err in rows:
        print(
            f"{label:<{w}}  {ms:>10.3f}  {N / ms * 1e3:>9.2e}  {t_map / ms:>6.1f}x  "
            f"{t_shared / ms:>14.1f}x  {err:>9.1e}"
        )
    print("vs map = F.map(N) time / time; max|err| = max abs difference to F.map(N) output")


if __name__ == "__main__":
    main()
