"""Plots and animations are written headless; bad paths give clear errors."""

import shutil

import casadi as ca
import numpy as np
import pytest
from PIL import Image

from octoolbox import Plant
from octoolbox.plotting import animate, plot_path_3d, plot_trajectory
from octoolbox.simulation import simulate
from octoolbox.tasks import make_task


@pytest.fixture(scope="module")
def quad_run():
    task = make_task("quad", "fig8")
    hover = np.full(4, task.plant.params.hover_thrust)
    return task, simulate(task.plant, lambda x, t: hover, task.nominal_x0, 30, task.dt)


def test_trajectory_and_path_plots(tmp_path, quad_run):
    task, traj = quad_run
    ref = task.reference(0.0, traj.steps)[:, :12]
    plot_trajectory(traj, task.plant, tmp_path / "states.png", reference_states=ref)
    fig = plot_path_3d([traj, traj], task.curve, tmp_path / "path.png", labels=["a", "b"])
    assert Image.open(tmp_path / "states.png").size[0] > 300
    assert Image.open(tmp_path / "path.png").size[0] > 300
    zlim = fig.axes[0].get_zlim()
    assert zlim[1] - zlim[0] >= 1.0  # a flat lap is not drawn as a spike


def test_gif_animations(tmp_path, quad_run):
    task, traj = quad_run
    path = animate(traj, task.plant, tmp_path / "quad.gif", curve=task.curve, max_frames=5)
    gif = Image.open(path)
    assert gif.n_frames == 5
    cart = make_task("cartpole")
    ctraj = simulate(cart.plant, lambda x, t: np.zeros(1), cart.nominal_x0 + [0, 0.2, 0, 0], 10,
                     cart.dt)
    assert Image.open(animate(ctraj, cart.plant, tmp_path / "cart.gif", max_frames=4)).n_frames == 4


def test_animation_path_errors(tmp_path, quad_run):
    task, traj = quad_run
    with pytest.raises(ValueError, match=".gif or .mp4"):
        animate(traj, task.plant, tmp_path / "quad.avi")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ValueError, match="ffmpeg"):
            animate(traj, task.plant, tmp_path / "quad.mp4")


def test_any_plant_is_animated_as_strips_with_a_moving_cursor(tmp_path):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], -x[0] + u[0]),
                                   state_names=("q", "qdot"), state_units=("m", "m/s"),
                                   name="oscillator")
    traj = simulate(plant, lambda z, t: np.array([0.1]), [1.0, 0.0], 40, 0.05)
    path = animate(traj, plant, tmp_path / "osc.gif", max_frames=5)
    gif = Image.open(path)
    assert gif.n_frames == 5

    def cursor_column(frame: int) -> float:
        gif.seek(frame)
        rgb = np.asarray(gif.convert("RGB"), int)
        red = (rgb[..., 0] > 150) & (rgb[..., 1] < 130) & (rgb[..., 2] < 130)  # the cursor
        columns = np.flatnonzero(red.sum(axis=0) > rgb.shape[0] // 4)  # a tall red line
        assert columns.size, f"no cursor in frame {frame}"
        return float(columns.mean())

    positions = [cursor_column(k) for k in range(5)]
    assert all(b > a for a, b in zip(positions, positions[1:], strict=False))
