"""Plots and animations of trajectories (matplotlib, headless-safe).

- :func:`plot_trajectory`: states and inputs over time, one panel per signal
  group, with the reference dashed when given.
- :func:`plot_trajectories`: several trajectories (one per controller, say)
  overlaid, one panel per signal, one line per trajectory with its label.
- :func:`plot_path_3d`: the quadcopter's 3-D path against its target curve.
- :func:`animate`: an animation saved as GIF (pillow), or MP4 when the path
  ends in ``.mp4`` and ffmpeg is installed: a drawing of the cart-pole or the
  quadcopter, a drawing of one's own plant through a ``draw`` hook, and for
  any other plant the state and input strips over time with a moving time
  cursor.
- :func:`render_frame`: the last such frame as an RGB array (the environments' ``render``).
- :class:`Scene`: the figure behind both, built once and redrawn frame after
  frame by updating its artists' data (blitting: only the moving artists are
  drawn again).

Every plotting function returns the matplotlib ``Figure`` (or the written path) and
writes a file when ``path`` is given.

A drawing hook ``draw(ax) -> update`` draws a plant as a body: it is called once
with an empty axes, adds the artists the drawing is made of (and preferably
sets the axes limits), and returns ``update(state) -> artists``, which moves
those artists to the state ``(nx,)`` and returns them; :func:`animate` shows a
pendulum drawn so.
"""

from __future__ import annotations

import os
import shutil
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from octoolbox.model.plant import Plant
from octoolbox.protocol.curves import Curve
from octoolbox.simulation import Trajectory

Draw = Callable[[Any], Callable[[np.ndarray], Any]]
"""A drawing hook: ``draw(ax) -> update``, ``update(state (nx,)) -> artists``."""


def pyplot():
    """matplotlib's pyplot, on the Agg backend where no display or MPLBACKEND is set."""
    import matplotlib

    if os.environ.get("MPLBACKEND") is None and not os.environ.get("DISPLAY"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike | None) -> None:
    """Write ``fig`` to ``path`` (its folder made) at the toolbox's resolution; None: skip."""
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
        ``states (T+1, nx)``, ``inputs (T, nu)`` at ``times (T+1,)`` [s].
    plant : Plant
        Supplies signal names, units and input bounds.
    path : path, optional
        Where to write the figure (PNG, PDF, ...).
    reference_states : array_like, shape (T+1, nx), optional
        Drawn dashed over the states [state units].
    title : str, optional
        The figure's title.
    """
    plt = pyplot()
    fig, axes = _signal_axes(plt.figure, plant)
    _draw_signals(axes, traj, plant, reference_states)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return fig


def _signal_axes(new_figure, plant: Plant):
    """One panel per state group (shared unit) and one for the inputs, on a figure
    made by ``new_figure(figsize=...)`` (``pyplot.figure`` or ``Figure``)."""
    rows = len(_groups(plant)) + 1
    fig = new_figure(figsize=(8, 2.1 * rows))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)
    return fig, axes[:, 0]


def _signal_data(traj: Trajectory, plant: Plant) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(times, values)`` of every line :func:`_draw_signals` draws, in its order: the
    states panel by panel, then the inputs (at the start of their step)."""
    t = traj.times
    states = [(t, traj.states[:, i]) for idx in _groups(plant) for i in idx]
    return states + [(t[:-1], traj.inputs[:, j]) for j in range(plant.nu)]


def _draw_bounds(ax, lower: np.ndarray, upper: np.ndarray) -> None:
    """A dotted horizontal line at each distinct finite bound."""
    for bound in (np.atleast_1d(lower), np.atleast_1d(upper)):
        for b in np.unique(bound[np.isfinite(bound)]):
            ax.axhline(b, color="k", lw=0.6, ls=":")


def _draw_signals(axes, traj: Trajectory, plant: Plant, reference_states: Any = None) -> list:
    """States (grouped by unit) and inputs of ``traj`` on ``axes``; returns the signal
    lines (no reference lines) in the order of :func:`_signal_data`."""
    groups = _groups(plant)
    data = iter(_signal_data(traj, plant))
    lines = []
    for ax, idx in zip(axes, groups, strict=False):
        for i in idx:
            (line,) = ax.plot(*next(data), label=plant.state_names[i])
            lines.append(line)
            if reference_states is not None:
                ref = np.asarray(reference_states)[:, i]
                ax.plot(traj.times, ref, "--", color=line.get_color(), alpha=0.6)
        unit = plant.state_units[idx[0]]
        ax.set_ylabel(f"[{unit}]" if unit else "")
        ax.legend(loc="upper right", fontsize="small", ncol=len(idx))
        ax.grid(alpha=0.3)
    ax = axes[-1]
    for j in range(plant.nu):
        lines.append(ax.step(*next(data), where="post", label=plant.input_names[j])[0])
    _draw_bounds(ax, plant.u_min, plant.u_max)
    ax.set_ylabel(f"inputs [{plant.input_units[0]}]" if plant.input_units[0] else "inputs")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize="small", ncol=plant.nu)
    ax.grid(alpha=0.3)
    return lines


def _select(chosen: Sequence[int | str] | None, names: Sequence[str], what: str) -> list[int]:
    """Indices of ``chosen`` (indices or names of ``names``; all when ``None``)."""
    if chosen is None:
        return list(range(len(names)))
    picked = []
    for c in chosen:
        if isinstance(c, str):
            if c not in names:
                raise ValueError(f"no {what} named {c!r}; the plant's are {list(names)}")
            c = list(names).index(c)
        if not 0 <= int(c) < len(names):
            raise ValueError(f"{what} index {c} out of range for {len(names)} {what}s")
        picked.append(int(c))
    return picked


def plot_trajectories(
    trajectories: Mapping[str, Trajectory],
    plant: Plant,
    path: str | os.PathLike | None = None,
    states: Sequence[int | str] | None = None,
    inputs: Sequence[int | str] | None = None,
    reference_states: Any = None,
    title: str | None = None,
):
    """Several trajectories overlaid: one panel per signal, one line per trajectory.

    Each trajectory keeps its colour in every panel (state panels first, then
    input panels, in a grid of one or two columns); the first panel's legend
    names them (beside it when the panels are one column). Input bounds are
    drawn dotted, ``reference_states`` dashed black.

    Parameters
    ----------
    trajectories : mapping of str to Trajectory
        Label to trajectory, e.g. ``{"LQR": traj1, "MPC": traj2}``; each has
        ``states (T+1, nx)`` and ``inputs (T, nu)`` at ``times (T+1,)`` [s] (``T``
        may differ between them).
    plant : Plant
        Supplies signal names, units and input bounds.
    path : path, optional
        Where to write the figure (PNG, PDF, ...).
    states, inputs : sequence of int or str, optional
        The states / inputs to draw, by index or name (default all). An empty
        sequence draws none of them.
    reference_states : array_like, shape (nx,) or (T+1, nx), optional
        A set point (a constant line) or a reference on the first trajectory's
        times [state units].
    title : str, optional
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        No trajectory, no panel, or a state / input name or index the plant lacks.

    Examples
    --------
    >>> plot_trajectories({"LQR": lqr_run, "MPC": mpc_run}, plant, "compare.png",
    ...                   states=("x", "z"))  # doctest: +SKIP
    """
    if not trajectories:
        raise ValueError("plot_trajectories needs at least one trajectory")
    rows_x = _select(states, plant.state_names, "state")
    rows_u = _select(inputs, plant.input_names, "input")
    panels = len(rows_x) + len(rows_u)
    if panels == 0:
        raise ValueError("nothing to draw: no state and no input selected")
    plt = pyplot()
    cols = 1 if panels <= 4 else 2
    rows = -(-panels // cols)
    fig = plt.figure(figsize=(6.5 * cols, 1.9 * rows + 0.6))
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).T.ravel()  # column-major
    runs = list(trajectories.items())
    reference = None if reference_states is None else np.asarray(reference_states, float)
    for ax, i in zip(axes, rows_x, strict=False):
        for n, (label, tr) in enumerate(runs):
            ax.plot(tr.times, tr.states[:, i], color=f"C{n}", label=label)
        if reference is not None and reference.ndim == 1:
            ax.axhline(reference[i], color="k", lw=0.8, ls="--", label="reference")
        elif reference is not None:
            ax.plot(runs[0][1].times, reference[:, i], "k--", lw=0.8, label="reference")
        unit = plant.state_units[i]
        ax.set_ylabel(f"{plant.state_names[i]} [{unit}]" if unit else plant.state_names[i])
    for ax, j in zip(axes[len(rows_x):], rows_u, strict=False):
        for n, (label, tr) in enumerate(runs):
            ax.step(tr.times[:-1], tr.inputs[:, j], where="post", color=f"C{n}", label=label)
        _draw_bounds(ax, plant.u_min[j], plant.u_max[j])
        unit = plant.input_units[j]
        ax.set_ylabel(f"{plant.input_names[j]} [{unit}]" if unit else plant.input_names[j])
    for ax in axes[:panels]:
        ax.grid(alpha=0.3)
        ax.tick_params(labelbottom=True)
    for ax in axes[panels:]:
        ax.set_visible(False)
    for ax in (axes[rows - 1], axes[panels - 1]):
        ax.set_xlabel("time [s]")
    if cols == 1:  # beside the first panel, off the lines
        axes[0].legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        axes[0].legend(fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return fig


def plot_path_3d(
    trajectories: Trajectory | list[Trajectory],
    curve: Curve,
    path: str | os.PathLike | None = None,
    labels: list[str] | None = None,
    title: str | None = None,
):
    """The positions (states 0..2) of one or more trajectories against ``curve``."""
    plt = pyplot()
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
    save_figure(fig, path)
    return fig


class Scene:
    """One figure drawing a plant, redrawn frame after frame by updating its artists.

    The figure and its artists are made once; :meth:`load` binds a trajectory
    (setting limits and the plotted signals), :meth:`show` moves the artists to
    a step of it, and :meth:`image` draws that step: the whole figure the first
    time and whenever a still artist or a limit changed (matplotlib marks the
    figure stale then, as a moving artist does not), keeping it as the
    background, and otherwise only the moving artists over that background
    (blitting). :func:`animate` and :func:`render_frame` draw through a scene.

    Examples
    --------
    >>> scene = Scene(plant, draw=pendulum)  # doctest: +SKIP
    >>> scene.load(traj)
    >>> frames = [scene.image(k).copy() for k in range(len(traj.times))]

    Parameters
    ----------
    plant : Plant
        The cart-pole and the quadcopter (built by
        :func:`~octoolbox.plants.CartPole`, :func:`~octoolbox.plants.Quadcopter`)
        are drawn as bodies; any other plant as its state and input strips
        over time (the panels of :func:`plot_trajectory`) with a time cursor,
        unless ``draw`` is given.
    curve : Curve, optional
        The quadcopter's target curve, drawn dashed.
    draw : callable, optional
        A drawing hook ``draw(ax) -> update`` (see the module docstring):
        called once with the empty axes, it adds the artists of the body and
        returns ``update(state)``, which moves them to ``state (nx,)`` [state
        units] and returns them (one artist or a sequence). When the hook
        leaves the axes autoscaling (sets no limits), :meth:`load` sets them to
        the extent of the artists over the trajectory. A ``t = ... s`` label
        is drawn as the axes' left title.

    Attributes
    ----------
    fig : matplotlib.figure.Figure
        The one figure (not registered with pyplot), on an Agg canvas.
    canvas : matplotlib.backends.backend_agg.FigureCanvasAgg
        ``fig``'s canvas.
    artists : tuple of matplotlib.artist.Artist
        The moving artists, as the last :meth:`show` returned them (the same
        objects every frame).
    background_rgba : ndarray, shape (height, width, 4), uint8, or None
        The figure without its moving artists, as last drawn whole (``None``
        before the first :meth:`image`).
    """

    def __init__(self, plant: Plant, curve: Curve | None = None, draw: Draw | None = None):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.plant, self.curve, self.draw = plant, curve, draw
        if draw is not None:
            build = _hook_scene
        else:
            build = {"cartpole": _cartpole_scene, "quadcopter": _quad_scene}.get(
                _drawing(plant), _strip_scene)
        self.fig, self._bind = build(Figure, plant, curve, draw)
        self.canvas = FigureCanvasAgg(self.fig)
        self.artists: tuple = ()
        self._update: Callable[[int], Iterable] | None = None
        self._background = None
        self.background_rgba: np.ndarray | None = None

    def load(self, traj: Trajectory) -> None:
        """Bind ``traj`` (``states (T+1, nx)``, ``times (T+1,)`` [s]). The kept background
        stays valid unless binding changed a still artist or a limit (which marks the
        figure stale: a moving artist does not), so an episode rendered step by step
        with fixed limits is only blitted."""
        self._update = self._bind(traj)

    def show(self, k: int) -> tuple:
        """Move the artists to step ``k`` (``0 <= k <= T``) of the loaded trajectory; no drawing."""
        if self._update is None:
            raise RuntimeError("Scene.show before Scene.load: no trajectory to show")
        self.artists = tuple(self._update(int(k)))
        return self.artists

    def image(self, k: int) -> np.ndarray:
        """Step ``k`` drawn: the canvas's RGBA pixels ``(height, width, 4)`` uint8, a
        view that the next :meth:`image` overwrites (copy it to keep it)."""
        artists = self.show(k)
        if self._background is None or self.fig.stale:  # new limits or data: redraw all
            for artist in artists:
                artist.set_animated(True)  # left out of the full draw: the background
            self.canvas.draw()
            self._background = self.canvas.copy_from_bbox(self.fig.bbox)
            self.background_rgba = np.asarray(self.canvas.buffer_rgba()).copy()
        else:
            self.canvas.restore_region(self._background)
        for artist in sorted(artists, key=lambda a: a.get_zorder()):  # stable: z then order
            self.fig.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())


def _writer(path: Path, fps: int):
    """The movie writer for an ``.mp4`` path, ``None`` for a GIF (written by pillow here)."""
    from matplotlib import animation

    if path.suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ValueError(f"cannot write {str(path)!r}: MP4 needs ffmpeg; use a .gif path")
        return animation.FFMpegWriter(fps=fps)
    if path.suffix != ".gif":
        raise ValueError(f"animation path must end in .gif or .mp4; got {str(path)!r}")
    return None


def animate(
    traj: Trajectory,
    plant: Plant,
    path: str | os.PathLike,
    curve: Curve | None = None,
    fps: int = 25,
    max_frames: int = 200,
    draw: Draw | None = None,
) -> Path:
    """Animate a trajectory of any plant into ``path`` (.gif or .mp4).

    The cart-pole and the quadcopter (the plants built by
    :func:`~octoolbox.plants.CartPole` and :func:`~octoolbox.plants.Quadcopter`)
    are drawn; a plant of one's own is drawn by the hook ``draw``; any other
    plant is shown as its state and input strips over time (the panels of
    :func:`plot_trajectory`) with a cursor moving along them. Frames are
    subsampled to at most ``max_frames``. One figure is made and each frame
    only moves its artists (a :class:`Scene`); a GIF's frames share one
    256-colour palette.

    Parameters
    ----------
    traj : Trajectory
        ``states (T+1, nx)``, ``inputs (T, nu)`` at ``times (T+1,)`` [s].
    plant : Plant
        The plant ``traj`` belongs to (names, units, which drawing).
    path : path
        Ends in ``.gif`` or ``.mp4``.
    curve : Curve, optional
        The quadcopter's target curve, drawn dashed.
    fps : int
        Frames per second of the movie.
    max_frames : int
        At most this many frames, evenly spaced over the steps ``0..T``.
    draw : callable, optional
        A drawing hook ``draw(ax) -> update``, ``update(state (nx,)) -> artists``
        (see :class:`Scene`). A pendulum of length ``l`` [m], angle ``theta``
        [rad] in state 0 and hanging down at ``theta = 0``::

            def pendulum(ax):
                ax.set(xlim=(-1.2 * l, 1.2 * l), ylim=(-1.2 * l, 1.2 * l), aspect="equal")
                (rod,) = ax.plot([], [], "-o", lw=2)

                def update(state):
                    rod.set_data([0, l * np.sin(state[0])], [0, -l * np.cos(state[0])])
                    return (rod,)

                return update

            animate(traj, plant, "out/pendulum.gif", draw=pendulum)

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        ``path`` does not end in ``.gif`` or ``.mp4``, or ``.mp4`` without ffmpeg.
    """
    path = Path(path)
    writer = _writer(path, fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.unique(np.linspace(0, traj.states.shape[0] - 1, max_frames).astype(int))
    scene = Scene(plant, curve, draw)
    scene.load(traj)
    if writer is None:
        _save_gif(scene, frames, path, fps)
        return path
    with writer.saving(scene.fig, path, dpi=scene.fig.dpi):
        for k in frames:
            scene.show(k)
            writer.grab_frame()
    return path


def _save_gif(scene: Scene, frames: np.ndarray, path: Path, fps: int) -> None:
    """Draw ``frames`` of ``scene`` into the GIF ``path`` on one shared palette.

    The palette is the median cut of the background and a few frames. The
    background's pixels keep their palette entry; only the pixels a frame
    changes are mapped, each to its nearest palette colour. That is what makes a
    frame cheap: converting a whole frame costs about ten times its drawing.
    """
    from PIL import Image

    samples = [scene.image(k)[..., :3].copy() for k in frames[:: max(1, len(frames) // 3)]]
    height = samples[0].shape[0]
    montage = Image.fromarray(np.concatenate([scene.background_rgba[..., :3], *samples]))
    quantized = montage.convert("P", palette=Image.Palette.ADAPTIVE)
    palette = np.asarray(quantized.getpalette(), np.int32).reshape(-1, 3)
    base = np.asarray(quantized)[:height].copy()
    background = scene.background_rgba.view(np.uint32)[..., 0]
    images = []
    for k in frames:
        pixels = scene.image(k).view(np.uint32)[..., 0]  # one RGBA pixel per uint32
        changed = pixels != background
        index = base.copy()
        packed, where = np.unique(pixels[changed], return_inverse=True)
        colors = packed.view(np.uint8).reshape(-1, 4)[:, :3].astype(np.int32)
        distance = ((colors[:, None, :] - palette[None]) ** 2).sum(axis=2)
        index[changed] = distance.argmin(axis=1).astype(np.uint8)[where.ravel()]
        image = Image.frombytes("P", (index.shape[1], height), index.tobytes())
        image.putpalette(quantized.getpalette())
        images.append(image)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps),
                   loop=0)


_SCENES: OrderedDict[tuple[int, int, int], Scene] = OrderedDict()
_SCENES_KEPT = 8  # the figures render_frame keeps for reuse


def _scene(plant: Plant, curve: Curve | None, draw: Draw | None) -> Scene:
    """The kept scene of ``(plant, curve, draw)`` (the same objects), made when missing."""
    key = (id(plant), id(curve), id(draw))
    scene = _SCENES.get(key)
    if scene is None or scene.plant is not plant or scene.curve is not curve \
            or scene.draw is not draw:
        scene = _SCENES[key] = Scene(plant, curve, draw)
        while len(_SCENES) > _SCENES_KEPT:
            _SCENES.popitem(last=False)
    _SCENES.move_to_end(key)
    return scene


def render_frame(traj: Trajectory, plant: Plant, curve: Curve | None = None,
                 draw: Draw | None = None) -> np.ndarray:
    """A picture of ``traj`` at its last state as an RGB array ``(height, width, 3)`` uint8.

    The last frame :func:`animate` would draw: the cart-pole or the quadcopter
    (with its trail and ``curve``), the body drawn by the hook ``draw`` (see
    :func:`animate`), any other plant's state and input strips. The figure of
    each ``(plant, curve, draw)`` (the same objects) is made once and reused by
    later calls (the last eight are kept), so rendering an episode step by step
    does not rebuild it.

    Parameters
    ----------
    traj : Trajectory
        ``states (T+1, nx)``, ``inputs (T, nu)`` at ``times (T+1,)`` [s].
    plant : Plant
        The plant ``traj`` belongs to.
    curve : Curve, optional
        The quadcopter's target curve.
    draw : callable, optional
        A drawing hook ``draw(ax) -> update`` (see :class:`Scene`).
    """
    scene = _scene(plant, curve, draw)
    scene.load(traj)
    return scene.image(traj.states.shape[0] - 1)[..., :3].copy()


def _drawing(plant: Plant) -> str | None:
    """``"cartpole"`` or ``"quadcopter"`` for the built-in plants (by their parameter
    record, so a perturbed copy is drawn too), else ``None``."""
    from octoolbox.plants import CartPoleParams, QuadcopterParams

    if isinstance(plant.params, CartPoleParams) and plant.nx == 4:
        return "cartpole"
    if isinstance(plant.params, QuadcopterParams) and plant.nx == 12:
        return "quadcopter"
    return None


def _elapsed(traj: Trajectory, k: int) -> str:
    return f"t = {traj.times[k] - traj.times[0]:.2f} s"


def _strip_scene(Figure, plant: Plant, curve: Curve | None, draw: None):
    """States and inputs over time with a vertical cursor at the frame's time."""
    fig, axes = _signal_axes(Figure, plant)
    made: dict[str, Any] = {}

    def bind(traj: Trajectory):
        t0 = traj.times[0]
        if not made:  # the first trajectory makes the lines, later ones move them
            made["lines"] = _draw_signals(axes, traj, plant)
            made["cursors"] = [ax.axvline(t0, color="tab:red", lw=1.2) for ax in axes]
            made["label"] = axes[0].set_title(f"{plant.name}: t = 0.00 s")
            fig.tight_layout()
        else:
            for line, xy in zip(made["lines"], _signal_data(traj, plant), strict=True):
                line.set_data(*xy)
            for ax in axes:
                ax.relim()
                ax.autoscale_view()
        cursors, label = made["cursors"], made["label"]

        def update(k: int):
            t = traj.times[k]
            for c in cursors:
                c.set_xdata([t, t])
            label.set_text(f"{plant.name}: {_elapsed(traj, k)}")
            return (*cursors, label)

        return update

    return fig, bind


def _finite(X: np.ndarray) -> np.ndarray:
    """The rows of ``X`` with no non-finite entry (all of them when none is finite)."""
    rows = X[np.all(np.isfinite(X), axis=1)]
    return rows if rows.size else np.zeros((1, X.shape[1]))


def _limit(getter, setter, low: float, high: float) -> None:
    """``setter(low, high)`` unless the limits are those already (which keeps a scene's
    background: setting a limit marks the figure stale)."""
    if not np.allclose(getter(), (low, high), rtol=0, atol=1e-12):
        setter(low, high)


def _cartpole_scene(Figure, plant: Plant, curve: Curve | None, draw: None):
    from matplotlib.patches import Rectangle

    length = plant.params.pole_length
    fig = Figure(figsize=(7, 3))
    ax = fig.subplots()
    ax.set_ylim(-1.3 * length - 0.2, 1.3 * length + 0.2)
    ax.set_aspect("equal")
    ground = ax.axhline(0, color="k", lw=0.8)
    cart = Rectangle((0, -0.1), 0.4, 0.2, fc="tab:blue")
    ax.add_patch(cart)
    (pole,) = ax.plot([], [], "-o", lw=2, color="tab:orange")
    label = ax.text(0.02, 0.9, "", transform=ax.transAxes)

    def bind(traj: Trajectory):
        X = traj.states
        finite = _finite(X)
        _limit(ax.get_xlim, ax.set_xlim, finite[:, 0].min() - 1.0, finite[:, 0].max() + 1.0)

        def update(k: int):
            x, th = X[k, 0], X[k, 1]
            cart.set_x(x - 0.2)
            pole.set_data([x, x + length * np.sin(th)], [0, length * np.cos(th)])
            label.set_text(_elapsed(traj, k))
            return cart, ground, pole, label  # the ground is drawn over the cart, as before

        return update

    return fig, bind


def _quad_scene(Figure, plant: Plant, curve: Curve | None, draw: None):
    from octoolbox.plants.quadcopter import rotation_zyx

    arm = 2 * plant.params.arm_length
    fig = Figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    if curve is not None:
        ref = curve.points(256)
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.8)
    (trail,) = ax.plot([], [], [], lw=1, color="tab:blue")
    (arm_x,) = ax.plot([], [], [], "-o", lw=2, color="tab:red", ms=3)
    (arm_y,) = ax.plot([], [], [], "-o", lw=2, color="tab:gray", ms=3)
    tips = np.array([[arm, 0, 0], [-arm, 0, 0], [0, arm, 0], [0, -arm, 0]], float)

    def bind(traj: Trajectory):
        X = traj.states
        finite = _finite(X)
        axes = ((ax.get_xlim, ax.set_xlim), (ax.get_ylim, ax.set_ylim), (ax.get_zlim, ax.set_zlim))
        for i, (getter, setter) in enumerate(axes):
            _limit(getter, setter, finite[:, i].min() - 0.5, finite[:, i].max() + 0.5)

        def update(k: int):
            R = np.asarray(rotation_zyx(*(float(a) for a in X[k, 3:6])), float)
            W = X[k, :3] + tips @ R.T
            trail.set_data_3d(X[: k + 1, 0], X[: k + 1, 1], X[: k + 1, 2])
            arm_x.set_data_3d(W[:2, 0], W[:2, 1], W[:2, 2])
            arm_y.set_data_3d(W[2:, 0], W[2:, 1], W[2:, 2])
            return trail, arm_x, arm_y

        return update

    return fig, bind


def _artists(drawn: Any) -> tuple:
    """The artists an ``update`` returned (one artist or a sequence of them)."""
    from matplotlib.artist import Artist

    artists = (drawn,) if isinstance(drawn, Artist) else tuple(drawn or ())
    if not artists or not all(isinstance(a, Artist) for a in artists):
        raise TypeError(f"a draw hook's update(state) must return its artists; got {drawn!r}")
    return artists


def _hook_scene(Figure, plant: Plant, curve: Curve | None, draw: Draw):
    """A plant drawn by the user's hook ``draw(ax) -> update(state) -> artists``."""
    from matplotlib.transforms import Bbox

    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    move = draw(ax)
    if not callable(move):
        raise TypeError(f"draw(ax) must return update(state) -> artists; got {move!r}")
    autoscale = ax.get_autoscalex_on() or ax.get_autoscaley_on()
    label = ax.set_title("", loc="left", fontsize="medium")
    made: dict[str, np.ndarray] = {}  # the data box the limits were last set to

    def bind(traj: Trajectory):
        X = traj.states
        if autoscale:  # the extent of the body over (up to 200 of) the trajectory's states
            boxes = []
            for k in np.unique(np.linspace(0, len(X) - 1, 200).astype(int)):
                _artists(move(X[k]))
                ax.relim()
                if np.all(np.isfinite(ax.dataLim.get_points())):
                    boxes.append(ax.dataLim.frozen())
            if boxes:
                ax.dataLim.set(Bbox.union(boxes))
                if not np.array_equal(ax.dataLim.get_points(), made.get("box")):
                    made["box"] = ax.dataLim.get_points().copy()
                    ax.autoscale_view()  # only when it moves: a new limit redraws all

        def update(k: int):
            label.set_text(_elapsed(traj, k))
            return (*_artists(move(X[k])), label)

        return update

    return fig, bind
