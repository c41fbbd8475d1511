"""Plots and animations are written headless; bad paths give clear errors."""

import shutil

import casadi as ca
import numpy as np
import pytest
from PIL import Image

from octoolbox import Plant
from octoolbox.plotting import (
    Scene,
    animate,
    plot_path_3d,
    plot_trajectories,
    plot_trajectory,
    render_frame,
)
from octoolbox.protocol.tasks import make_task
from octoolbox.simulation import Trajectory, simulate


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


# --- the reused figure, the drawing hook and the overlay -------------------------------

LENGTH = 0.7  # [m]


def _pendulum():
    """A user plant without a built-in drawing: theta [rad] (0 hanging down), omega."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    return Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], -9.81 / LENGTH * ca.sin(x[0])
                                                            + u[0]),
                                  state_names=("theta", "omega"), state_units=("rad", "rad/s"),
                                  name="pendulum")


def _hook(calls: dict, limits: bool = True):
    """A pendulum drawing that counts its calls; the tip by a rotation of (0, -l)."""

    def draw(ax):
        calls["draw"] = calls.get("draw", 0) + 1
        if limits:
            ax.set(xlim=(-1.0, 1.0), ylim=(-1.0, 1.0), aspect="equal")
        (rod,) = ax.plot([], [], "-", color="k", lw=1)
        (tip,) = ax.plot([], [], "o", color="tab:green", ms=12)

        def update(state):
            calls["update"] = calls.get("update", 0) + 1
            c, s = np.cos(state[0]), np.sin(state[0])
            end = np.array([[c, -s], [s, c]]) @ np.array([0.0, -LENGTH])
            rod.set_data([0.0, end[0]], [0.0, end[1]])
            tip.set_data([end[0]], [end[1]])
            return rod, tip

        return update

    return draw


@pytest.fixture(scope="module")
def swing():
    plant = _pendulum()
    return plant, simulate(plant, lambda z, t: np.zeros(1), [2.0, 0.0], 5, 0.1)  # 6 states


def _by_hand(theta: float) -> tuple[float, float]:
    return LENGTH * np.sin(theta), -LENGTH * np.cos(theta)


def _count(monkeypatch, cls, method: str) -> list:
    """Record every call of ``cls.method``."""
    calls, original = [], getattr(cls, method)

    def counting(self, *args, **kwargs):
        calls.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, method, counting)
    return calls


def test_animate_draws_one_figure_once_and_then_moves_its_artists(tmp_path, monkeypatch, swing):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    plant, traj = swing
    figures = _count(monkeypatch, Figure, "__init__")
    full_draws = _count(monkeypatch, FigureCanvasAgg, "draw")
    calls: dict = {}
    gif = Image.open(animate(traj, plant, tmp_path / "swing.gif", draw=_hook(calls)))
    assert gif.n_frames == 6
    assert len(figures) == 1 and len(full_draws) == 1  # later frames are blitted
    assert calls["draw"] == 1
    # each frame moves the artists once; the palette is sampled from a few of them first
    assert 6 <= calls["update"] <= 6 + 4


def test_a_scene_keeps_its_figure_and_artists_across_frames(swing):
    plant, traj = swing
    scene = Scene(plant, draw=_hook({}))
    scene.load(traj)
    first = scene.image(0).copy()
    artists = scene.artists
    rod, tip = artists[:2]
    for k in range(1, 6):
        moved = scene.image(k)
        assert scene.artists == artists and all(a is b for a, b in zip(scene.artists, artists,
                                                                          strict=True))
        assert scene.fig.axes == [rod.axes]
        np.testing.assert_allclose(np.ravel(tip.get_data()), _by_hand(traj.states[k, 0]),
                                   atol=1e-12)
        np.testing.assert_allclose(np.ravel(rod.get_data()[0]), [0, _by_hand(traj.states[k, 0])[0]],
                                   atol=1e-12)
    assert np.abs(moved.astype(int) - first).max() > 100  # the body moved in the picture


def _green_centre(rgb: np.ndarray) -> np.ndarray:
    """Pixel (column, row) centre of the tab:green (44, 160, 44) disk."""
    green = (np.abs(rgb.astype(int) - (44, 160, 44)).max(axis=2) < 30)
    rows, cols = np.nonzero(green)
    assert rows.size > 50, "no tip drawn"
    return np.array([cols.mean(), rows.mean()])


def _expected_pixel(plant, traj, k: int) -> np.ndarray:
    """Where the tip at state ``k`` lies in the picture, by hand through the axes' transform."""
    scene = Scene(plant, draw=_hook({}))
    scene.load(traj)
    height = scene.image(0).shape[0]
    x, y = scene.fig.axes[0].transData.transform(_by_hand(traj.states[k, 0]))
    return np.array([x, height - y])


def test_the_hook_draws_the_tip_where_the_geometry_puts_it(tmp_path, swing):
    plant, traj = swing
    gif = Image.open(animate(traj, plant, tmp_path / "swing.gif", draw=_hook({})))
    centres = []
    for k in range(6):  # one frame per state
        gif.seek(k)
        centres.append(_green_centre(np.asarray(gif.convert("RGB"))))
        np.testing.assert_allclose(centres[-1], _expected_pixel(plant, traj, k), atol=1.5)
    assert np.ptp(np.array(centres)[:, 0]) > 20  # it swings across the picture
    last = render_frame(traj, plant, draw=_hook({}))
    np.testing.assert_allclose(_green_centre(last), _expected_pixel(plant, traj, 5), atol=1.5)


def test_a_hook_without_limits_is_framed_by_the_whole_swing(swing):
    plant, traj = swing
    scene = Scene(plant, draw=_hook({}, limits=False))
    scene.load(traj)
    scene.image(0)
    ax = scene.fig.axes[0]
    x, y = _by_hand(traj.states[:, 0])
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= min(0, x.min()) and x1 >= max(0, x.max())
    assert y0 <= min(0, y.min()) and y1 >= max(0, y.max())


def test_render_frame_reuses_its_figure_step_after_step(monkeypatch, swing):
    from matplotlib.figure import Figure

    _, traj = swing
    plant = _pendulum()  # objects no earlier render_frame has seen: no kept figure yet
    figures = _count(monkeypatch, Figure, "__init__")
    hook = _hook({})
    cart = make_task("cartpole")
    ctraj = simulate(cart.plant, lambda x, t: np.zeros(1), cart.nominal_x0, 4, cart.dt)
    for k in range(1, 5):
        part = Trajectory(traj.times[: k + 1], traj.states[: k + 1], traj.inputs[:k],
                          traj.solve_time[:k])
        for image in (render_frame(part, plant), render_frame(part, plant, draw=hook),
                      render_frame(ctraj, cart.plant)):
            assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
        np.testing.assert_allclose(_green_centre(render_frame(part, plant, draw=hook)),
                                   _expected_pixel(plant, traj, k), atol=1.5)
    assert len(figures) == 3 + 4  # strips, hook, cart-pole; one _expected_pixel scene a step


def test_a_hook_must_return_an_update_that_returns_artists(tmp_path, swing):
    plant, traj = swing
    with pytest.raises(TypeError, match="update"):
        animate(traj, plant, tmp_path / "a.gif", draw=lambda ax: None)
    with pytest.raises(TypeError, match="artists"):
        animate(traj, plant, tmp_path / "b.gif", draw=lambda ax: (lambda state: None))


def test_plot_trajectories_overlays_one_labelled_line_per_run(tmp_path):
    task = make_task("cartpole")
    plant = task.plant
    runs = {name: simulate(plant, lambda x, t, f=f: np.array([f]), task.nominal_x0, 20, task.dt)
            for name, f in (("push", 1.0), ("pull", -1.0), ("none", 0.0))}
    fig = plot_trajectories(runs, plant, tmp_path / "overlay.png", states=("x", 1),
                            reference_states=np.zeros(4))
    assert Image.open(tmp_path / "overlay.png").size[0] > 300
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 3  # x, theta, force
    for ax, (kind, i) in zip(axes, [("state", 0), ("state", 1), ("input", 0)], strict=True):
        labelled = [ln for ln in ax.get_lines() if ln.get_label() in runs]
        assert [ln.get_label() for ln in labelled] == list(runs)
        assert len({ln.get_color() for ln in labelled}) == 3
        for line, traj in zip(labelled, runs.values(), strict=True):
            t, values = (traj.times, traj.states[:, i]) if kind == "state" else (
                traj.times[:-1], traj.inputs[:, i])
            np.testing.assert_array_equal(line.get_xdata(), t)
            np.testing.assert_array_equal(line.get_ydata(), values)
    legend = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert legend == [*runs, "reference"]
    assert axes[0].get_ylabel() == "x [m]" and axes[2].get_ylabel().startswith("force")
    colours = [[ln.get_color() for ln in ax.get_lines() if ln.get_label() in runs] for ax in axes]
    assert colours[0] == colours[1] == colours[2]  # a run keeps its colour in every panel
    with pytest.raises(ValueError, match="no state named 'phi'"):
        plot_trajectories(runs, plant, states=("phi",))
