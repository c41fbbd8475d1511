"""Animation time: a 200-frame GIF of a user plant, today's way against the reused figure.

The plant is a pendulum made with ``Plant.from_expressions`` (no built-in drawing),
simulated for ``--frames - 1`` steps so that every state is one frame. Timed, in one
process, each writing its GIF into a temporary directory:

- ``rebuild`` (the baseline): the per-frame approach of ``octoolbox.plotting`` before
  the figure was reused, copied below unchanged (``_old_*``): each frame is
  ``render_frame`` of the episode so far, which builds the state-and-input strips
  figure, lays it out, draws it and closes it; the frames are written as the
  pillow writer wrote them (each converted to its own palette);
- ``old animate``: the ``animate`` of that time, also copied below: one figure, but
  ``FuncAnimation`` + ``PillowWriter`` redraw and re-save the whole figure per frame
  (``--no-old-animate`` skips it);
- ``new animate``: ``octoolbox.plotting.animate`` (one :class:`~octoolbox.plotting.Scene`,
  blitting, one shared palette), the same strips picture;
- ``new animate, draw hook``: the same with ``draw=`` drawing the pendulum as a body;
- ``new render_frame``: ``render_frame`` of the episode so far, frame by frame (the
  environments' ``render``), reusing its figure.

Each prints its wall time and the ratio of the baseline's time over it; the mean
absolute pixel difference between the old and the new strips GIFs (0..255) checks
that the picture is the same. The last line is one JSON object. Example::

    .venv/bin/python bench/plotting.py            # 200 frames
    .venv/bin/python bench/plotting.py --frames 50 --no-old-animate
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from octoolbox import Plant  # noqa: E402
from octoolbox.plotting import animate, render_frame  # noqa: E402
from octoolbox.simulation import Trajectory, simulate  # noqa: E402

LENGTH = 0.8  # [m]


def pendulum_plant() -> Plant:
    """A damped pendulum, ``theta = 0`` hanging down, torque input [N m]."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    xdot = ca.vertcat(x[1], -9.81 / LENGTH * ca.sin(x[0]) - 0.1 * x[1] + u[0])
    return Plant.from_expressions(x=x, u=u, xdot=xdot, state_names=("theta", "omega"),
                                  state_units=("rad", "rad/s"), input_names=("torque",),
                                  input_units=("N m",), u_min=[-2.0], u_max=[2.0],
                                  name="pendulum")


def draw_pendulum(ax):
    """The draw hook: the rod and the bob at ``(l sin theta, -l cos theta)``."""
    ax.set(xlim=(-1.2 * LENGTH, 1.2 * LENGTH), ylim=(-1.2 * LENGTH, 1.2 * LENGTH),
           aspect="equal")
    ax.plot([0], [0], "ks")
    (rod,) = ax.plot([], [], "-o", lw=2, color="tab:orange", ms=10)

    def update(state):
        th = state[0]
        rod.set_data([0.0, LENGTH * np.sin(th)], [0.0, -LENGTH * np.cos(th)])
        return (rod,)

    return update


def prefix(traj: Trajectory, k: int) -> Trajectory:
    """The episode up to step ``k`` (what an environment's ``render`` draws)."""
    return Trajectory(traj.times[: k + 1], traj.states[: k + 1], traj.inputs[:k],
                      traj.solve_time[:k])


# ---------------------------------------------------------------------------------------
# The baseline: octoolbox/plotting.py as it was (commit 272e443), the parts a plant
# without a drawing goes through, unchanged but for the ``_old_`` prefix.
# ---------------------------------------------------------------------------------------


def _old_pyplot():
    import matplotlib

    if os.environ.get("MPLBACKEND") is None and not os.environ.get("DISPLAY"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _old_groups(plant: Plant) -> list[list[int]]:
    groups: dict[str, list[int]] = {}
    for i, unit in enumerate(plant.state_units):
        groups.setdefault(unit, []).append(i)
    return list(groups.values())


def _old_signal_axes(plt, plant: Plant):
    rows = len(_old_groups(plant)) + 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.1 * rows), sharex=True, squeeze=False)
    return fig, axes[:, 0]


def _old_draw_signals(axes, traj: Trajectory, plant: Plant, reference_states=None) -> None:
    groups = _old_groups(plant)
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


def _old_strip_frames(plt, traj: Trajectory, plant: Plant):
    fig, axes = _old_signal_axes(plt, plant)
    _old_draw_signals(axes, traj, plant)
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


def _old_render_frame(traj: Trajectory, plant: Plant) -> np.ndarray:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    plt = _old_pyplot()
    fig, update = _old_strip_frames(plt, traj, plant)
    update(traj.states.shape[0] - 1)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def _old_animate(traj: Trajectory, plant: Plant, path: Path, fps: int = 25,
                 max_frames: int = 200) -> Path:
    from matplotlib import animation

    plt = _old_pyplot()
    writer = animation.PillowWriter(fps=fps)
    frames = np.unique(np.linspace(0, traj.states.shape[0] - 1, max_frames).astype(int))
    fig, update = _old_strip_frames(plt, traj, plant)
    anim = animation.FuncAnimation(fig, update, frames=frames, blit=False)
    anim.save(path, writer=writer)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------


def write_gif(images: list[np.ndarray], path: Path, fps: int = 25) -> None:
    """RGB frames as the pillow writer saved them (each frame its own palette)."""
    frames = [Image.fromarray(im) for im in images]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                   loop=0)


def gif_difference(a: Path, b: Path) -> float:
    """Mean absolute difference of the two GIFs' RGB pixels over their common frames."""
    ga, gb = Image.open(a), Image.open(b)
    diffs = []
    for k in range(min(ga.n_frames, gb.n_frames)):
        ga.seek(k)
        gb.seek(k)
        pa, pb = (np.asarray(g.convert("RGB"), float) for g in (ga, gb))
        if pa.shape != pb.shape:
            return float("nan")
        diffs.append(np.abs(pa - pb).mean())
    return float(np.mean(diffs))


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--no-old-animate", action="store_true")
    args = parser.parse_args(argv)
    n = args.frames
    plant = pendulum_plant()
    traj = simulate(plant, lambda x, t: np.array([0.3 * np.sin(2 * t)]), [2.0, 0.0], n - 1,
                    0.02)
    assert traj.states.shape[0] == n, traj.states.shape
    load = os.getloadavg()[0]
    print(f"pendulum plant, {n} frames, 1-min load average {load:.2f}, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    times: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        times["rebuild"] = timed(lambda: write_gif(
            [_old_render_frame(prefix(traj, k), plant) for k in range(n)], out / "rebuild.gif"))
        if not args.no_old_animate:
            times["old animate"] = timed(
                lambda: _old_animate(traj, plant, out / "old.gif", max_frames=n))
        times["new animate"] = timed(lambda: animate(traj, plant, out / "new.gif", max_frames=n))
        times["new animate, draw hook"] = timed(
            lambda: animate(traj, plant, out / "hook.gif", max_frames=n, draw=draw_pendulum))
        times["new render_frame"] = timed(lambda: write_gif(
            [render_frame(prefix(traj, k), plant) for k in range(n)], out / "render.gif"))
        frames = {name: Image.open(out / f).n_frames for name, f in (
            ("new animate", "new.gif"), ("new animate, draw hook", "hook.gif"))}
        same = gif_difference(out / ("old.gif" if "old animate" in times else "rebuild.gif"),
                              out / "new.gif")
    base = times["rebuild"]
    print(f"{'':<24} {'wall [s]':>9} {'per frame [ms]':>15} {'rebuild / it':>13}")
    for name, t in times.items():
        print(f"{name:<24} {t:>9.2f} {1e3 * t / n:>15.1f} {base / t:>12.1f}x")
    print(f"frames written: {frames}; mean |old - new| strips pixel difference {same:.2f} / 255")
    print(json.dumps({
        "frames": n,
        "load_average_1min_before": round(load, 2),
        "seconds": {k: round(v, 2) for k, v in times.items()},
        "ratio_rebuild_over_new_animate": round(base / times["new animate"], 1),
        "ratio_rebuild_over_new_animate_draw_hook": round(
            base / times["new animate, draw hook"], 1),
        "ratio_old_animate_over_new_animate": round(
            times["old animate"] / times["new animate"], 1) if "old animate" in times else None,
        "gif_frames": frames,
        "mean_pixel_difference_old_new": round(same, 3),
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
