"""Benchmark: MPC-iLQG against do-mpc, CasADi IPOPT and CasADi SQP-RTI on the quad circle.

Run with ``python bench/expert.py [--steps 250] [--horizons 20,50] [--skip-dompc]``.

For every horizon ``H``, each controller flies ``--steps`` closed-loop steps of
the quadcopter circle (protocol ``dt = 0.02 s``) from ``task.nominal_x0`` on
the nominal plant, with the same discrete RK4 model, the same cost
(``task.cost``: running ``l(x, u, r)`` and terminal ``lf(x, r)``), the same
reference preview and the same input bounds:

* ``ilqg``: :class:`octoolbox.controllers.ilqg.ILQG`, one iteration per MPC
  step, warm-started by shifting (native code when a C compiler is present);
* ``do-mpc``: do-mpc's MPC with a *discrete* model (the same RK4 map),
  IPOPT, its own warm start (previous solution);
* ``ipopt``: CasADi ``nlpsol`` IPOPT on a multiple-shooting NLP, warm-started
  with the shifted primal and dual solution (``warm_start_init_point``);
* ``sqp-rti``: CasADi ``sqpmethod`` with ``qrqp``, one SQP iteration per step
  (real-time iteration), exact Hessian, warm-started like ``ipopt``.

Timed is the solver call only (reference generation excluded for everybody).
Reported: median and 95th percentile of the per-step time [ms], the
closed-loop protocol cost (sum of distances to the curve) and the ratios
ours / peer. Only numbers from one run are comparable (shared CPUs).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from collections.abc import Callable

import casadi as ca
import numpy as np

from octoolbox.controllers.base import MPC, shift_and_pad
from octoolbox.controllers.ilqg import ILQG, ILQGConfig
from octoolbox.protocol.tasks import Task, make_task
from octoolbox.simulation import simulate

_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded")


class TimedController:
    """Controller protocol around ``solve(x, t) -> u``; records the solve times [s]."""

    def __init__(self, solve: Callable[[np.ndarray, float], np.ndarray]) -> None:
        self.solve = solve
        self.times: list[float] = []

    def reset(self, seed: int | None = None) -> None:
        self.times = []

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        return self.solve(x, t)


# ------------------------------------------------------------------ multiple shooting
class MultipleShooting:
    """A warm-started multiple-shooting MPC with a CasADi NLP solver.

    Decision variables ``w = [vec(X) (nx (H+1)), vec(U) (nu H)]``, parameters
    ``[x_init, vec(R)]``, constraints ``x_0 = x_init`` and
    ``x_{k+1} = F(x_k, u_k, p)``. After each solve the primal and dual
    solution are shifted by one step (last step repeated) as the next guess.
    """

    def __init__(self, task: Task, horizon: int, plugin: str, options: dict) -> None:
        model, cost = task.model(), task.cost
        nx, nu, nr, H = model.nx, model.nu, cost.nr, horizon
        X = ca.SX.sym("X", nx, H + 1)
        U = ca.SX.sym("U", nu, H)
        x_init = ca.SX.sym("x_init", nx)
        R = ca.SX.sym("R", nr, H + 1)
        p = ca.DM(model.p)
        J = cost.terminal(X[:, H], R[:, H])
        g = [X[:, 0] - x_init]
        for k in range(H):
            J += cost.running(X[:, k], U[:, k], R[:, k])
            g.append(model.F(X[:, k], U[:, k], p) - X[:, k + 1])
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "p": ca.vertcat(x_init, ca.vec(R)),
               "f": J, "g": ca.vertcat(*g)}
        self.solver = ca.nlpsol(f"ms_{plugin}", plugin, nlp, options)
        self.nx, self.nu, self.H = nx, nu, H
        self.lbw = np.r_[np.full(nx * (H + 1), -np.inf), np.tile(model.u_min, H)]
        self.ubw = np.r_[np.full(nx * (H + 1), np.inf), np.tile(model.u_max, H)]
        self.task = task
        hover = np.tile(task.cost.default_reference[nx:], (H, 1))
        X0 = np.tile(task.nominal_x0, (H + 1, 1))
        self.w = np.r_[X0.ravel(), hover.ravel()]
        self.lam_x = np.zeros_like(self.w)
        self.lam_g = np.zeros(nx * (H + 1))
        self.times: list[float] = []
        self.failures = 0

    def _shift(self, v: np.ndarray, blocks: list[tuple[int, int]]) -> np.ndarray:
        out = v.copy()
        start = 0
        for count, width in blocks:
            seq = v[start : start + count * width].reshape(count, width)
            out[start : start + count * width] = shift_and_pad(seq).ravel()
            start += count * width
        return out

    def reset(self, seed: int | None = None) -> None:
        self.times = []

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        ref = self.task.reference(t, self.H)
        nx, nu, H = self.nx, self.nu, self.H
        start = time.perf_counter()
        sol = self.solver(x0=self.w, lam_x0=self.lam_x, lam_g0=self.lam_g, p=np.r_[x, ref.ravel()],
                          lbx=self.lbw, ubx=self.ubw, lbg=0, ubg=0)
        self.times.append(time.perf_counter() - start)
        if self.solver.stats()["return_status"] not in _OK_STATUS:
            self.failures += 1
        w = np.asarray(sol["x"]).ravel()
        u0 = w[nx * (H + 1) : nx * (H + 1) + nu].copy()
        primal = [(H + 1, nx), (H, nu)]
        self.w = self._shift(w, primal)
        self.lam_x = self._shift(np.asarray(sol["lam_x"]).ravel(), primal)
        self.lam_g = self._shift(np.asarray(sol["lam_g"]).ravel(), [(H + 1, nx)])
        return u0


def ipopt_controller(task: Task, horizon: int) -> MultipleShooting:
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-4}
    return MultipleShooting(task, horizon, "ipopt", opts)


def rti_controller(task: Task, horizon: int) -> MultipleShooting:
    opts = {"qpsol": "qrqp", "max_iter": 1, "print_header": False, "print_iteration": False,
            "print_status": False, "print_time": False, "error_on_fail": False,
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False}}
    return MultipleShooting(task, horizon, "sqpmethod", opts)


# ------------------------------------------------------------------ do-mpc
def dompc_controller(task: Task, horizon: int):
    """do-mpc MPC on the discrete RK4 model with IPOPT; ``None`` if do-mpc is missing."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            import do_mpc
        except ImportError:
            return None
    model_def, cost = task.model(), task.cost
    model = do_mpc.model.Model("discrete")
    x = model.set_variable("_x", "x", shape=(model_def.nx, 1))
    u = model.set_variable("_u", "u", shape=(model_def.nu, 1))
    r = model.set_variable("_tvp", "r", shape=(cost.nr, 1))
    model.set_rhs("x", model_def.F(x, u, ca.DM(model_def.p)))
    model.setup()
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = horizon
    mpc.settings.t_step = task.dt
    mpc.settings.n_robust = 0
    mpc.settings.store_full_solution = False
    mpc.settings.supress_ipopt_output()
    mpc.set_objective(lterm=cost.running(x, u, r), mterm=cost.terminal(x, r))
    mpc.set_rterm(u=0.0)
    mpc.bounds["lower", "_u", "u"] = model_def.u_min
    mpc.bounds["upper", "_u", "u"] = model_def.u_max
    template = mpc.get_tvp_template()

    def tvp(t_now):
        ref = task.reference(float(np.asarray(t_now).ravel()[0]), horizon)
        for k in range(horizon + 1):
            template["_tvp", k, "r"] = ref[k]
        return template

    mpc.set_tvp_fun(tvp)
    with warnings.catch_warnings():  # do-mpc's own numpy-on-casadi notices
        warnings.simplefilter("ignore")
        mpc.setup()
    mpc.x0 = task.nominal_x0
    mpc.u0 = task.cost.default_reference[model_def.nx :]
    mpc.set_initial_guess()
    times: list[float] = []

    def solve(xk: np.ndarray, t: float) -> np.ndarray:
        start = time.perf_counter()
        mpc.t0 = t
        uk = np.asarray(mpc.make_step(xk.reshape(-1, 1))).ravel()
        times.append(time.perf_counter() - start)
        return uk

    ctrl = TimedController(solve)
    ctrl.times = times
    return ctrl


# ------------------------------------------------------------------ running
def run(task: Task, name: str, horizon: int, steps: int) -> dict | None:
    """Closed-loop run of one controller; timing statistics and the protocol cost."""
    extra = ""
    if name == "ilqg":
        planner = ILQG(task.model(), task.cost, horizon, ILQGConfig(max_iterations=1))
        ctrl = MPC(planner, reference=task.reference)
        extra = f"native={planner.native}, compile {planner.compile_seconds:.1f} s"
    elif name == "do-mpc":
        ctrl = dompc_controller(task, horizon)
        if ctrl is None:
            print("  do-mpc is not installed: skipped (pip install do-mpc)")
            return None
    elif name == "ipopt":
        ctrl = ipopt_controller(task, horizon)
    else:
        ctrl = rti_controller(task, horizon)
    traj = simulate(task.plant, ctrl, task.nominal_x0, steps, task.dt)
    times = np.asarray(ctrl.solve_times if name == "ilqg" else ctrl.times) * 1e3
    if getattr(ctrl, "failures", 0):
        extra = f"{ctrl.failures} solver failures"
    return {
        "name": name,
        "median": float(np.median(times)),
        "p95": float(np.percentile(times, 95)),
        "cost": task.metric(traj.states),
        "diverged": traj.diverged,
        "note": extra,
    }


def table(rows: list[dict], horizon: int, steps: int) -> str:
    ours = next(r for r in rows if r["name"] == "ilqg")
    lines = [
        f"quadcopter circle, H = {horizon}, {steps} closed-loop steps (dt = 0.02 s)",
        f"{'method':<10} {'median ms':>10} {'p95 ms':>8} {'cost':>9} "
        f"{'ours/peer time':>15} {'speed-up':>9} {'ours/peer cost':>15}  note",
    ]
    for r in rows:
        ratio_t = ours["median"] / r["median"]
        ratio_c = ours["cost"] / r["cost"] if r["cost"] > 0 else float("nan")
        lines.append(
            f"{r['name']:<10} {r['median']:>10.3f} {r['p95']:>8.3f} {r['cost']:>9.4f} "
            f"{ratio_t:>15.4f} {1 / ratio_t:>8.1f}x {ratio_c:>15.3f}  {r['note']}"
            + (" DIVERGED" if r["diverged"] else "")
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=250, help="closed-loop steps per run")
    parser.add_argument("--horizons", default="20,50", help="comma-separated horizons")
    parser.add_argument("--skip-dompc", action="store_true", help="do not run do-mpc")
    args = parser.parse_args(argv)
    horizons = [int(h) for h in args.horizons.split(",") if h.strip()]
    task = make_task("quad", "circle")
    print(f"casadi {ca.__version__}, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f} (timings are only comparable within one run)")
    names = ["ilqg", "sqp-rti", "ipopt"] + ([] if args.skip_dompc else ["do-mpc"])
    for horizon in horizons:
        rows = []
        for name in names:
            print(f"  running {name} H={horizon} ...", flush=True)
            result = run(task, name, horizon, args.steps)
            if result is not None:
                rows.append(result)
        print(table(rows, horizon, args.steps), flush=True)
        print()


if __name__ == "__main__":
    main()
