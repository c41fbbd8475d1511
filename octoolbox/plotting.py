"""Plots and animations of trajectories (matplotlib, headless-safe).

- :func:`plot_trajectory`: states and inputs over time, one panel per signal
  group, with the reference dashed when given.
- :func:`plot_path_3d`: the quadcopter's 3-D path against its target curve.
- :func:`animate`: an animation saved as GIF (pillow), or MP4 when the path
  ends in ``.mp4`` and ffmpeg is installed: a drawing of the cart-pole or the
  quadcopter, and for any other plant the state and input strips over time
  with a moving time cursor.
- :func:`render_frame`: the last such frame as an RGB array (the environments' ``render``).

Every function returns the matplotlib ``Figure`` (or the written path) and
writes a file when ``path`` is given.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from octoolbox.plant import Plant
from octoolbox.simulation import Trajectory
from octoolbox.trajectories import Curve


def _pyplot():
    import matplotlib

    if os.environ.get("MPLBACKEND") is None and not os.environ.get("DISPLAY"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike | None) -> None:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")


def _groups(plant: Plant) -> list[list[int]]:
    """Group states that share a unit (positions, angles, ...) into one panel each."""
    groups: dict[str, list[int]] = {}
    for i, unit in enumerate(plant.state_units):
        groups.setdefault(unit, []).append(i)
    return list(groups.values())


def plot_trajectory(
    traj: Trajectory,
    plant: Plant,
    path: str | os.PathLike | None = None,
    reference_states: Any = None,
    title: str | None = None,
):
    """States and inputs of ``traj`` against time.

    Parameters
    ----------
    traj : Trajectory
    plant : Plant
        Supplies signal names, units and input bounds.
    path : path, optional
        Where to write the figure (PNG, PDF, ...).
    reference_states : array_like, shape (T+1, nx), optional
        Drawn dashed over the states.
    """
    plt = _pyplot()
    fig, axes = _signal_axes(plt, plant)
    _draw_signals(axes, traj, plant, reference_states)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
    return fig


def _signal_axes(plt, plant: Plant):
    """One panel per state group (shared unit) and one for the inputs."""
    rows = len(_groups(plant)) + 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.1 * rows), sharex=True, squeeze=False)
    return fig, axes[:, 0]


def _draw_signals(axes, traj: Trajectory, plant: Plant, reference_states: Any = None) -> None:
    """States (grouped by unit) and inputs of ``traj`` on ``axes``."""
    groups = _groups(plant)
    t = traj.times
    for ax, idx in zip(axes, groups, strict=False):
        for i in idx:
            (line,) = ax.plot(t, traj.states[:, i], label=plant.state_names[i])
            if reference_states is not None:
                ref = np.asarray(reference_states)[:, i]
                ax.plot(t, ref, "--", color=line.get_color(), alpha=0.6)
        unit = plant.state_units[idx[0]]
        ax.set_ylabel(f"[{unit}]" if unit else "")
        ax.legend(loc="upper right", fontsize="small", ncol=len(idx))
        ax.grid(alpha=0.3)
    ax = axes[-1]
    for j in range(plant.nu):
        ax.step(t[:-1], traj.inputs[:, j], where="post", label=plant.input_names[j])
    for bound in (plant.u_min, plant.u_max):
        finite = np.isfinite(bound)
        for b in np.unique(bound[finite]):
            ax.axhline(b, color="k", lw=0.6, ls=":")
    ax.set_ylabel(f"inputs [{plant.input_units[0]}]" if plant.input_units[0] else "inputs")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize="small", ncol=plant.nu)
    ax.grid(alpha=0.3)


def plot_path_3d(
    trajectories: Trajectory | list[Trajectory],
    curve: Curve,
    path: str | os.PathLike | None = None,
    labels: list[str] | None = None,
    title: str | None = None,
):
    """The positions (states 0..2) of one or more trajectories against ``curve``."""
    plt = _pyplot()
    trajs = [trajectories] if isinstance(trajectories, Trajectory) else list(trajectories)
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    ref = curve.points(512)
    ref = np.vstack([ref, ref[:1]])
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label=f"target ({curve.kind})")
    for i, tr in enumerate(trajs):
        P = tr.states[:, :3]
        label = labels[i] if labels else (None if len(trajs) > 1 else "flown")
        ax.plot(P[:, 0], P[:, 1], P[:, 2], lw=1.2, label=label)
        ax.scatter(*P[0], s=12)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    heights = np.concatenate([ref[:, 2]] + [tr.states[:, 2] for tr in trajs])
    heights = heights[np.isfinite(heights)]
    ax.set_zlim(heights.min() - 0.5, heights.max() + 0.5)  # a flat lap is not a spike
    if labels or len(trajs) == 1:
        ax.legend(loc="upper left", fontsize="small")
    if title:
        ax.set_title(title)
    _save(fig, path)
    return fig


def _writer(path: Path, fps: int):
    from matplotlib import animation

    if path.suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ValueError(f"cannot write {str(path)!r}: MP4 needs ffmpeg; use a .gif path")
        return animation.FFMpegWriter(fps=fps)
    if path.suffix != ".gif":
        raise ValueError(f"animation path must end in .gif or .mp4; got {str(path)!r}")
    return animation.PillowWriter(fps=fps)


def animate(
    traj: Trajectory,
    plant: Plant,
    path: str | os.PathLike,
    curve: Curve | None = None,
    fps: int = 25,
    max_frames: int = 200,
) -> Path:
    """Animate a trajectory of any plant into ``path`` (.gif or .mp4).

    The cart-pole and the quadcopter (the plants built by
    :func:`~octoolbox.plants.CartPole` and :func:`~octoolbox.plants.Quadcopter`)
    are drawn; any other plant is shown as its state and input strips over time
    (the panels of :func:`plot_trajectory`) with a cursor moving along them.
    Frames are subsampled to at most ``max_frames``.

    Raises
    ------
    ValueError
        ``path`` does not end in ``.gif`` or ``.mp4``, or ``.mp4`` without ffmpeg.
    """
    from matplotlib import animation

    plt = _pyplot()
    path = Path(path)
    writer = _writer(path, fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.unique(np.linspace(0, traj.states.shape[0] - 1, max_frames).astype(int))
    fig, update = _frames(plt, traj, plant, curve)
    anim = animation.FuncAnimation(fig, update, frames=frames, blit=False)
    anim.save(path, writer=writer)
    plt.close(fig)
    return path


def _frames(plt, traj: Trajectory, plant: Plant, curve: Curve | None):
    """``(fig, update(k))`` drawing ``plant`` at step ``k`` of ``traj``."""
    drawing = _drawing(plant)
    if drawing == "cartpole":
        return _cartpole_frames(plt, traj, plant)
    if drawing == "quadcopter":
        return _quad_frames(plt, traj, plant, curve)
    return _strip_frames(plt, traj, plant)


def render_frame(traj: Trajectory, plant: Plant, curve: Curve | None = None) -> np.ndarray:
    """A picture of ``traj`` at its last state as an RGB array ``(height, width, 3)`` uint8.

    The last frame :func:`animate` would draw: the cart-pole or the quadcopter (with its
    trail and ``curve``), any other plant's state and input strips.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    plt = _pyplot()
    fig, update = _frames(plt, traj, plant, curve)
    update(traj.states.shape[0] - 1)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def _drawing(plant: Plant) -> str | None:
    """``"cartpole"`` or ``"quadcopter"`` for the built-in plants (by their parameter
    record, so a perturbed copy is drawn too), else ``None``."""
    from octoolbox.plants import CartPoleParams, QuadcopterParams

    if isinstance(plant.params, CartPoleParams) and plant.nx == 4:
        return "cartpole"
    if isinstance(plant.params, QuadcopterParams) and plant.nx == 12:
        return "quadcopter"
    return None


def _strip_frames(plt, traj: Trajectory, plant: Plant):
    """States and inputs over time with a vertical cursor at the frame's time."""
    fig, axes = _signal_axes(plt, plant)
    _draw_signals(axes, traj, plant)
    t0 = traj.times[0]
    cursors = [ax.axvline(t0, color="tab:red", lw=1.2) for ax in axes]
    label = axes[0].set_title(f"{plant.name}: t = 0.00 s")
    fig.tight_layout()

    def update(k: int):
        t = traj.times[k]
        for c in cursors:
            c.set_xdata([t, t])
        label.set_text(f"{plant.name}: t = {t - t0:.2f} s")
        return (*cursors, label)

    return fig, update


def _cartpole_frames(plt, traj: Trajectory, plant: Plant):
    length = plant.params.pole_length
    X = traj.states
    finite = X[np.all(np.isfinite(X), axis=1)]
    lo, hi = finite[:, 0].min() - 1.0, finite[:, 0].max() + 1.0
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.set_xlim(lo, hi)
    ax.set_ylim(-1.3 * length - 0.2, 1.3 * length + 0.2)
    ax.set_aspect("equal")
    ax.axhline(0, color="k", lw=0.8)
    cart = plt.Rectangle((0, -0.1), 0.4, 0.2, fc="tab:blue")
    ax.add_patch(cart)
    (pole,) = ax.plot([], [], "-o", lw=2, color="tab:orange")
    label = ax.text(0.02, 0.9, "", transform=ax.transAxes)

    def update(k: int):
        x, th = X[k, 0], X[k, 1]
        cart.set_x(x - 0.2)
        pole.set_data([x, x + length * np.sin(th)], [0, length * np.cos(th)])
        label.set_text(f"t = {traj.times[k] - traj.times[0]:.2f} s")
        return cart, pole, label

    return fig, update


def _quad_frames(plt, traj: Trajectory, plant: Plant, curve: Curve | None):
    from octoolbox.plants.quadcopter import rotation_zyx

    arm = 2 * plant.params.arm_length
    X = traj.states
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    if curve is not None:
        ref = curve.points(256)
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.8)
    finite = X[np.all(np.isfinite(X), axis=1)]
    for i, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(finite[:, i].min() - 0.5, finite[:, i].max() + 0.5)
    (trail,) = ax.plot([], [], [], lw=1, color="tab:blue")
    (arm_x,) = ax.plot([], [], [], "-o", lw=2, color="tab:red", ms=3)
    (arm_y,) = ax.plot([], [], [], "-o", lw=2, color="tab:gray", ms=3)
    tips = np.array([[arm, 0, 0], [-arm, 0, 0], [0, arm, 0], [0, -arm, 0]], float)

    def update(k: int):
        R = np.asarray(rotation_zyx(*(float(a) for a in X[k, 3:6])), float)
        W = X[k, :3] + tips @ R.T
        trail.set_data_3d(X[: k + 1, 0], X[: k + 1, 1], X[: k + 1, 2])
        arm_x.set_data_3d(W[:2, 0], W[:2, 1], W[:2, 2])
        arm_y.set_data_3d(W[2:, 0], W[2:, 1], W[2:, 2])
        return trail, arm_x, arm_y

    return fig, update
