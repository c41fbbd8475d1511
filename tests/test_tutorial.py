"""The coursework tutorial (examples/04_custom_plant_mpc.py) reaches its goals.

Truths computed here, independently of the toolbox: the LQR gain from the
planar quadrotor's hand-derived linearization at hover, sampled by RK4 (at an
equilibrium the Jacobian of the RK4 map is the RK4 map of the linear system,
``I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24``), and solved by
``control.dlqr``; and the outcome of every closed loop against the target.
"""

from __future__ import annotations

import importlib.util
import os
import runpy
from math import factorial
from pathlib import Path

import control
import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "examples" / "04_custom_plant_mpc.py"


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory):
    os.environ.setdefault("MPLBACKEND", "Agg")
    out = tmp_path_factory.mktemp("tutorial")
    old = os.environ.get("OCTOOLBOX_OUT")
    os.environ["OCTOOLBOX_OUT"] = str(out)
    try:
        ns = runpy.run_path(str(SCRIPT), run_name="tutorial")
    finally:
        if old is None:
            os.environ.pop("OCTOOLBOX_OUT")
        else:
            os.environ["OCTOOLBOX_OUT"] = old
        import matplotlib.pyplot as plt

        plt.close("all")
    ns["out"] = out
    return ns


def rk4_of_linear(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    Ad = sum(np.linalg.matrix_power(h * A, k) / factorial(k) for k in range(5))
    series = sum(np.linalg.matrix_power(h * A, k) / factorial(k + 1) for k in range(4))
    return Ad, h * series @ B


def test_lqr_gain_equals_dlqr_of_the_hand_linearization(tutorial):
    m, a, inertia, g = 1.0, 0.2, 0.01, 9.81  # the tutorial's nominal parameters
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 2] = -g  # y'' = -(f1 + f2) sin(phi) / m, with f1 + f2 = m g at hover
    B = np.zeros((6, 2))
    B[4] = 1 / m
    B[5] = [-a / inertia, a / inertia]
    Ad, Bd = rk4_of_linear(A, B, tutorial["dt"])
    K, _, _ = control.dlqr(Ad, Bd, tutorial["Q"], tutorial["R"])
    np.testing.assert_allclose(tutorial["lqr"].K, K, rtol=1e-8, atol=1e-10)


def test_every_controller_reaches_the_target_and_stays_near_it_when_heavier(tutorial):
    expected = {"LQR", "iLQG-MPC"}
    if importlib.util.find_spec("torch") is not None:
        expected.add("MPPI-MPC")
    assert set(tutorial["controllers"]) == expected
    target = tutorial["x_target"][:2]
    for (label, case), traj in tutorial["results"].items():
        assert not traj.diverged, (label, case)
        final_error = np.linalg.norm(traj.states[-1, :2] - target)
        # Nominal: on target. 30 % heavier, no integral action: a steady height
        # offset of about (0.3 m g / 2) / K_z = 0.22 m for the LQR, similar for the MPCs.
        # MPPI's sampled plans jitter around the target: over MPPI seeds 0-11 its nominal
        # final error ranged 0.01-0.15 m (a third above 0.05 m, with main's code as with
        # the compiled rollout), so it gets its own nominal limit.
        nominal = 0.2 if label == "MPPI-MPC" else 0.05
        limit = nominal if case == "nominal" else 0.35
        assert final_error < limit, (label, case, final_error)
        assert np.all(np.abs(traj.states[:, 2]) < 1.0), (label, case)  # never near flipping


def test_heavier_plant_settles_below_the_target_by_the_lqr_prediction(tutorial):
    # Steady state of u = u_eq - K (x - x_eq) carrying 1.3 m g with the x-offset and
    # attitude at zero: the height error dz solves sum_i K[i, z] dz = -0.3 m g.
    K = tutorial["lqr"].K
    dz = -0.3 * 1.0 * 9.81 / K[:, 1].sum()
    z_final = tutorial["results"]["LQR", "mass +30 %"].states[-1, 1]
    assert z_final - 1.0 == pytest.approx(dz, abs=0.01)


def test_tutorial_writes_its_figures(tutorial):
    names = {p.name for p in tutorial["out"].glob("*.png")}
    assert names == {"04_custom_plant_mpc.png", "04_custom_plant_mpc_thrust.png"}
