"""Reference curves for the quadcopter: circle and figure-of-8.

Both lie in the horizontal plane at height ``z = 1 m`` and take one lap per
``period`` seconds (15 s), ``w = 2 pi / period``:

- circle: ``p(t) = [r cos(w t), r sin(w t), z]``;
- figure-of-8 (lemniscate of Gerono): ``p(t) = [a sin(w t), a sin(w t) cos(w t), z]``.

A :class:`Curve` gives position, velocity and acceleration analytically, the
hover feed-forward (attitude and per-rotor thrust that produce the reference
acceleration), and the distance of arbitrary points to the curve (the
protocol's tracking metric).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from octoolbox.checks import check_choice, check_positive


@dataclasses.dataclass(frozen=True)
class Curve:
    """A closed planar reference curve at constant height.

    Attributes
    ----------
    kind : {"circle", "fig8"}
    size : float
        Radius (circle) or half-width ``a`` (figure-of-8) [m].
    height : float
        Height ``z`` of the plane [m].
    period : float
        Time for one lap [s].
    """

    kind: str = "circle"
    size: float = 1.0
    height: float = 1.0
    period: float = 15.0

    def __post_init__(self) -> None:
        check_choice(self.kind, "curve", ("circle", "fig8"))
        check_positive(self.size, "size")
        check_positive(self.period, "period")

    @property
    def omega(self) -> float:
        """Angular rate ``w = 2 pi / period`` [rad/s]."""
        return 2 * np.pi / self.period

    def position(self, t) -> np.ndarray:
        """Positions ``(T, 3)`` [m] at times ``t (T,)`` [s]."""
        return self._derivative(np.atleast_1d(np.asarray(t, float)), 0)

    def velocity(self, t) -> np.ndarray:
        """Velocities ``(T, 3)`` [m/s]."""
        return self._derivative(np.atleast_1d(np.asarray(t, float)), 1)

    def acceleration(self, t) -> np.ndarray:
        """Accelerations ``(T, 3)`` [m/s^2]."""
        return self._derivative(np.atleast_1d(np.asarray(t, float)), 2)

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        w, a = self.omega, self.size
        s, c = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        out = np.zeros((t.size, 3))
        if self.kind == "circle":
            xy = [(c, s), (-w * s, w * c), (-(w**2) * c, -(w**2) * s)][order]
        else:  # sin(wt) cos(wt) = sin(2wt) / 2
            xy = [
                (s, s2 / 2),
                (w * c, w * c2),
                (-(w**2) * s, -2 * w**2 * s2),
            ][order]
        out[:, 0] = a * xy[0]
        out[:, 1] = a * xy[1]
        if order == 0:
            out[:, 2] = self.height
        return out

    def points(self, n: int = 4096) -> np.ndarray:
        """``n`` points ``(n, 3)`` evenly spaced in time over one lap."""
        return self.position(np.arange(n) * self.period / n)

    def distance(self, positions) -> np.ndarray:
        """Distance [m] of each position ``(N, 3)`` to the nearest point of the curve.

        Exact for the circle; for the figure-of-8 the projection onto a closed
        polyline of 4096 vertices (chord error below 1e-6 m).
        """
        P = np.asarray(positions, float).reshape(-1, 3)
        if self.kind == "circle":
            rho = np.hypot(P[:, 0], P[:, 1])
            return np.hypot(rho - self.size, P[:, 2] - self.height)
        return _polyline_distance(P, self._vertices)

    @functools.cached_property
    def _vertices(self) -> np.ndarray:
        """The polyline of :meth:`distance`, built once per curve (an environment step uses it)."""
        return self.points()

    def feedforward(self, t, mass: float, gravity: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
        """Attitude ``(T, 3)`` [rad] and per-rotor thrust ``(T,)`` [N] for the reference.

        With yaw 0 the thrust direction ``a + g e_z`` fixes roll and pitch:
        ``roll = asin(-a_y / |a + g e_z|)``, ``pitch = atan2(a_x, a_z + g)``, and
        each of the four rotors carries ``m |a + g e_z| / 4``.
        """
        acc = self.acceleration(t)
        lift = acc + np.array([0.0, 0.0, gravity])
        norm = np.linalg.norm(lift, axis=1)
        att = np.zeros((acc.shape[0], 3))
        att[:, 0] = np.arcsin(-lift[:, 1] / norm)
        att[:, 1] = np.arctan2(lift[:, 0], lift[:, 2])
        return att, mass * norm / 4

    def nearest_time(self, positions, velocities=None, velocity_scale: float = 0.0) -> np.ndarray:
        """Times ``(N,)`` in ``[0, period)`` [s] of the reference point nearest each state.

        "Nearest" minimises ``|p - p(t)|^2 + velocity_scale^2 |v - v(t)|^2`` over the
        :meth:`points` grid of one lap (4096 times, ``period / 4096`` apart): positions
        ``(N, 3)`` [m], velocities ``(N, 3)`` [m/s] (needed when ``velocity_scale > 0``),
        ``velocity_scale`` [s]. A velocity term tells apart the figure-of-8's two branches,
        which cross at the same position.

        Raises
        ------
        ValueError
            A negative ``velocity_scale``, or one above 0 without velocities, or shapes
            that are not ``(N, 3)``.
        """
        if not np.isfinite(velocity_scale) or velocity_scale < 0:
            raise ValueError(f"velocity_scale must be >= 0 [s]; got {velocity_scale!r}")
        P = np.asarray(positions, float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"positions must have shape (N, 3); got {P.shape}")
        grid, query = self._vertices, P
        if velocity_scale > 0:
            if velocities is None:
                raise ValueError("velocity_scale > 0 needs the velocities")
            V = np.asarray(velocities, float)
            if V.shape != P.shape:
                raise ValueError(f"velocities must have the positions' shape {P.shape}; got "
                                 f"{V.shape}")
            grid = np.hstack([grid, velocity_scale * self._vertex_velocities])
            query = np.hstack([P, velocity_scale * V])
        return self._vertex_times[_nearest_vertex(query, grid)]

    @functools.cached_property
    def _vertex_times(self) -> np.ndarray:
        """The times ``(4096,)`` [s] of :attr:`_vertices`."""
        return np.arange(self._vertices.shape[0]) * self.period / self._vertices.shape[0]

    @functools.cached_property
    def _vertex_velocities(self) -> np.ndarray:
        """The reference velocities ``(4096, 3)`` [m/s] at :attr:`_vertex_times`."""
        return self.velocity(self._vertex_times)

    def phase_time(self, phase) -> np.ndarray:
        """Time [s] at which the reference is at ``phase`` [rad] of its lap."""
        return np.asarray(phase, float) / self.omega


def _nearest_vertex(P: np.ndarray, V: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Index ``(N,)`` of the row of ``V (M, d)`` nearest each row of ``P (N, d)``.

    ``|p - v|^2`` up to the per-point constant ``|p|^2``, as one matrix product per ``chunk``
    points (so memory stays ``chunk x M`` however many points).
    """
    v2 = (V * V).sum(1)
    out = np.empty(P.shape[0], dtype=int)
    for start in range(0, P.shape[0], chunk):
        pts = P[start : start + chunk]
        out[start : start + chunk] = np.argmin(v2[None, :] - 2.0 * (pts @ V.T), axis=1)
    return out


def _polyline_distance(P: np.ndarray, V: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance of points ``P (N, 3)`` to the closed polyline through ``V (M, 3)``."""
    n_v = V.shape[0]
    out = np.empty(P.shape[0])
    for start in range(0, P.shape[0], chunk):
        pts = P[start : start + chunk]
        # only the nearest vertex is searched for; the distance itself is computed exactly
        # on the two segments that meet there
        nearest = _nearest_vertex(pts, V, chunk)
        best = np.full(pts.shape[0], np.inf)
        for shift in (-1, 0):  # the two segments that meet at the nearest vertex
            i0 = (nearest + shift) % n_v
            a, b = V[i0], V[(i0 + 1) % n_v]
            ab = b - a
            s = np.clip(((pts - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(pts - (a + s[:, None] * ab), axis=1))
        out[start : start + chunk] = best
    return out
