"""Plots and animations are written headless; bad paths give clear errors."""

import shutil

import numpy as np
import pytest
from PIL import Image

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
