"""Every example script runs headless, prints numbers that meet a physical criterion, and draws
its figures."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("[0-9]*.py"))
NUMBER = r"(-?\d+(?:\.\d*)?(?:e[-+]?\d+)?)"


def _value(out: str, label: str) -> float:
    """The number printed after ``label`` (a regular expression)."""
    match = re.search(label + r"\s*" + NUMBER, out)
    assert match, f"no {label!r} in the output:\n{out}"
    return float(match.group(1))


def _lqr_hover(out: str) -> None:
    assert _value(out, r"largest closed-loop pole magnitude:") < 1  # stable
    assert _value(out, r"final position error \[m\]:") < 1e-3  # back at hover after 10 s


def _free_swing(out: str) -> None:
    energy = {float(f): (float(a), float(b)) for f, a, b in re.findall(
        r"friction " + NUMBER + r": energy " + NUMBER + r" J -> " + NUMBER + " J", out)}
    assert set(energy) == {0.0, 0.1}, out
    start, end = energy[0.0]
    assert abs(end - start) <= 1e-4  # frictionless: energy conserved (to the printed digits)
    start, end = energy[0.1]
    assert end < start - 1e-3  # friction dissipates


def _user_plant(out: str) -> None:
    assert _value(out, r"angle error after 3 s \[rad\]:") < 1e-3  # held upright
    assert _value(out, r"with 60 % more mass:") < 1e-2  # and with the heavier pendulum


def _custom_plant_mpc(out: str) -> None:
    errors = {(case.strip(), label): float(e) for case, label, e in re.findall(
        r"^\s*(nominal|mass \+30 %)\s+(\S+): final position error " + NUMBER, out, re.M)}
    assert len(errors) == 6, out
    assert errors["nominal", "LQR"] < 0.01 and errors["nominal", "iLQG-MPC"] < 0.01
    assert errors["nominal", "MPPI-MPC"] < 0.1
    # Without integral action the LQR settles where the thrust its height error asks for
    # carries the extra weight: f1 + f2 = 2 u_hover + (K_1z + K_2z) dz = 1.3 m g, so
    # dz = 0.3 m g / (K_1z + K_2z) with K's height column as printed (m = 1 kg).
    rows = re.search(r"LQR gain K:\s*\[\[([^\]]*)\]\s*\[([^\]]*)\]\]", out)
    assert rows, out
    K_z = sum(float(row.split()[1]) for row in rows.groups())
    assert errors["mass +30 %", "LQR"] == pytest.approx(0.3 * 9.81 / K_z, abs=2e-3)
    for label in ("iLQG-MPC", "MPPI-MPC"):  # the MPCs sag too, and stay near the target
        assert 0.1 < errors["mass +30 %", label] < 0.5


def _offset_free(out: str) -> None:
    errors = {label.strip(): float(e) for label, e in re.findall(
        r"^\s*(.+?): final position error " + NUMBER + " m", out, re.M)}
    assert len(errors) == 4, out
    assert errors["LQR"] > 0.1 and errors["MPC"] > 0.1  # the plain controllers sag
    assert errors["LQR + integral action"] < 0.01 and errors["offset-free MPC"] < 0.01
    # the estimate is the missing thrust of the 30 % heavier quadrotor: -0.3 m g / 4 per rotor
    d = re.search(r"disturbance \[N per rotor\]: \[([^\]]*)\]", out)
    assert d and all(abs(float(v) + 0.3 * 9.81 / 4) < 1e-3 for v in d.group(1).split())


def _ppo_swingup(out: str) -> None:
    expert = _value(out, r"MPC expert: mean return")
    zero = _value(out, r"zero action: mean return")
    # returns are minus the protocol cost: the expert succeeds (cost <= 100) and costs
    # under a tenth of what doing nothing costs
    assert -100 <= expert and -expert <= -0.1 * zero
    if "stable-baselines3 is not installed" in out:
        return
    ppo = _value(out, r"PPO after \d+ steps: mean return")
    assert -1e4 < ppo < expert  # far from converged, as the text says


def _learn_own_plant(out: str) -> None:
    for policy in ("mpc-fnn", "pinet"):  # both runs trained, saved and loaded back
        files = re.search(policy + r": best DAgger iteration \d+, files \[([^\]]*)\]", out)
        assert files, out
        assert {"'config.json'", "'metrics.jsonl'", "'policy.pt'"} <= {
            f.strip() for f in files.group(1).split(",")}
        nominal = _value(out, policy + r": nominal cost")
        torque = _value(out, policy + r": nominal cost \S+, largest \|torque\|")
        assert np.isfinite(nominal) and 0 <= torque <= 2.0  # within the motor's 2 N m
        assert 0 <= _value(out, policy + r": .*success on 16 starts") <= 1
    # the task is one a policy can learn: the expert brings most starts up, doing nothing none
    expert = _value(out, r"expert \(iLQG-MPC\): success on 16 starts")
    zero = _value(out, r"zero torque: success on 16 starts")
    assert expert >= 0.5 and zero == 0
    expert_cost = _value(out, r"expert \(iLQG-MPC\): .*mean cost")
    assert expert_cost < _value(out, r"zero torque: .*mean cost")


CHECKS = {
    "01_lqr_hover": _lqr_hover,
    "02_cartpole_free_swing": _free_swing,
    "03_user_defined_plant": _user_plant,
    "04_custom_plant_mpc": _custom_plant_mpc,
    "05_offset_free": _offset_free,
    "06_ppo_swingup": _ppo_swingup,
    "07_learn_own_plant": _learn_own_plant,
}


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg", OCTOOLBOX_OUT=str(tmp_path))
    result = subprocess.run([sys.executable, str(script)], env=env, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    CHECKS[script.stem](result.stdout)
    figures = list(tmp_path.glob(f"{script.stem}*.png"))
    assert figures, "example wrote no figure"
    for path in figures:  # a drawn figure, not an empty canvas
        pixels = np.asarray(Image.open(path).convert("L"), float)
        assert min(pixels.shape) >= 200 and pixels.std() > 5, path.name


def test_every_example_has_a_check():
    assert len(EXAMPLES) >= 3 and {p.stem for p in EXAMPLES} == set(CHECKS)
