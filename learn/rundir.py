"""The run directory of an imitation run: its checks, its resume state and its commits.

Files (``out``)::

    config.json       the resolved RunConfig
    dataset.npz       the aggregated dataset (tagged by iteration)
    state.pt          the commit record: last completed iteration, policy,
                      optimizer, metrics, best iteration
    policies/iter_NNN.pt, policy.pt (the best)
    metrics.jsonl     one JSON line per completed iteration

:class:`RunDir` owns these paths. :meth:`RunDir.open` checks the directory against the
requested configuration (empty or new; holding a run only with ``resume``, and then the
same configuration, ``device`` aside) and writes ``config.json``; :meth:`RunDir.load_state`
reads the last commit back; :meth:`RunDir.save_dataset` and :meth:`RunDir.commit` write an
iteration's files. Every file is written to a temporary name and renamed
(:mod:`octoolbox_learn.runfiles`), ``state.pt`` after the dataset and the iteration's checkpoint and
before ``metrics.jsonl`` and ``policy.pt`` (which are rebuilt from it on resume), so a run
killed at any moment resumes from its last completed iteration.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from octoolbox_learn.datasets import Dataset
from octoolbox_learn.runfiles import read_json, read_torch, write_text, write_torch


class RunDirError(ValueError):
    """The run directory cannot be used with the requested configuration."""


class RunDir:
    """The files of one imitation run under ``path`` (see the module docstring).

    Parameters
    ----------
    path : path
        The run directory; created by :meth:`open` if missing.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.config_path = self.path / "config.json"
        self.state_path = self.path / "state.pt"
        self.dataset_path = self.path / "dataset.npz"

    def checkpoint_path(self, iteration: int) -> Path:
        """``policies/iter_NNN.pt``: the policy after ``iteration``."""
        return self.path / "policies" / f"iter_{iteration:03d}.pt"

    # ------------------------------------------------------------------ checks
    def open(self, config: Any, resume: bool) -> None:
        """Check the directory for ``config`` and write its ``config.json``.

        ``config`` is a :class:`octoolbox_learn.dagger.RunConfig` (anything with ``to_dict()`` and a
        ``from_dict`` class method). Raises :class:`RunDirError` if ``resume`` is asked of a
        directory without a run, if a directory that is not empty holds no run, if a run is
        there without ``resume``, or if the run's configuration differs from ``config``
        (``device`` aside), listing every differing field.
        """
        wanted = config.to_dict()
        if not self.config_path.exists():
            self._check_new(resume)
        if self.state_path.exists() or self.config_path.exists():
            self._check_resumable(type(config), wanted, resume)
        self.path.mkdir(parents=True, exist_ok=True)
        write_text(self.config_path, json.dumps(wanted, indent=2) + "\n")

    def _check_new(self, resume: bool) -> None:
        """Without ``config.json``: nothing to resume, and nothing else may be there."""
        if resume:
            raise RunDirError(
                f"nothing to resume: {str(self.path)!r} holds no run (no config.json); "
                f"drop --resume to start one there"
            )
        foreign = sorted(p.name for p in self.path.iterdir()) if self.path.is_dir() else []
        if foreign:
            raise RunDirError(
                f"{str(self.path)!r} is not empty and holds no run ({', '.join(foreign[:5])}"
                f"{', ...' if len(foreign) > 5 else ''}); choose a new or empty --out"
            )

    def _check_resumable(self, config_type: Any, wanted: dict[str, Any], resume: bool) -> None:
        """A run is there: only ``resume`` of the same configuration may continue it."""
        if not resume:
            raise RunDirError(
                f"run directory {str(self.path)!r} already holds a run; pass --resume to "
                f"continue it or choose another --out"
            )
        saved = read_json(self.config_path)
        try:  # options added since the run was started take their defaults, as the run did
            saved = config_type.from_dict(saved).to_dict()
        except (KeyError, TypeError, ValueError):
            pass  # a foreign or damaged config: the raw difference says what is wrong
        diff = [d for d in config_diff(saved, wanted) if not d.startswith("device:")]
        if diff:
            raise RunDirError(
                f"cannot resume {str(self.path)!r}: its configuration differs from the "
                f"requested one:\n  " + "\n  ".join(diff)
            )

    def is_complete(self, config: Any) -> bool:
        """Whether the directory holds ``config``'s run finished: the same configuration
        (``device`` aside, compared as :meth:`open` does), a ``metrics.jsonl`` row for every
        iteration and ``policy.pt``. Reads only those small files; False if one is missing
        or damaged."""
        metrics, policy = self.path / "metrics.jsonl", self.path / "policy.pt"
        if not (self.config_path.is_file() and metrics.is_file() and policy.is_file()):
            return False
        try:
            saved = type(config).from_dict(read_json(self.config_path)).to_dict()
            rows = [row for row in metrics.read_text().splitlines() if row.strip()]
        except (OSError, KeyError, TypeError, ValueError):
            return False
        diff = [d for d in config_diff(saved, config.to_dict()) if not d.startswith("device:")]
        return not diff and len(rows) >= config.dagger.iterations

    # ------------------------------------------------------------------ resume
    def load_state(self, map_location: Any = "cpu") -> dict[str, Any] | None:
        """The last commit (``state.pt``: ``iteration``, ``policy``, ``optimizer``,
        ``metrics``, ``best``), or None before the first one."""
        if not self.state_path.exists():
            return None
        return read_torch(self.state_path, map_location=map_location)

    def load_dataset(self, iteration: int) -> Dataset:
        """The aggregated dataset up to ``iteration`` (a later, uncommitted one dropped)."""
        return Dataset.load(self.dataset_path).upto(iteration)

    def load_best(self, map_location: Any = "cpu") -> dict[str, Any]:
        """``policy.pt``: the best iteration's checkpoint with its ``iteration``,
        ``val_success`` and ``val_cost``."""
        return read_torch(self.path / "policy.pt", map_location=map_location)

    # ------------------------------------------------------------------ commits
    def save_dataset(self, data: Dataset) -> None:
        """Replace ``dataset.npz`` by ``data`` (atomically)."""
        data.save(self.dataset_path)

    def commit(
        self,
        iteration: int,
        checkpoint: dict[str, Any],
        optimizer: dict[str, Any],
        metrics: list[dict[str, Any]],
        best: dict[str, Any],
    ) -> None:
        """Commit ``iteration``: its checkpoint, then ``state.pt``, then the outputs.

        Call after :meth:`save_dataset` with the iteration's dataset. ``optimizer`` is the
        optimizer's state dict, ``metrics`` one row per completed iteration, ``best`` the
        best iteration's ``{"iteration", "val_success", "val_cost"}``.
        """
        write_torch(self.checkpoint_path(iteration), checkpoint)
        write_torch(self.state_path, {"iteration": iteration, "policy": checkpoint,
                                      "optimizer": optimizer, "metrics": metrics, "best": best})
        self.write_outputs(metrics, best)

    def write_outputs(self, metrics: list[dict[str, Any]], best: dict[str, Any] | None) -> None:
        """``metrics.jsonl`` and ``policy.pt`` (the best iteration) from the committed state."""
        write_text(self.path / "metrics.jsonl", "".join(json.dumps(r) + "\n" for r in metrics))
        if best is not None:
            ckpt = read_torch(self.checkpoint_path(best["iteration"]))
            ckpt.update(iteration=int(best["iteration"]), val_success=float(best["val_success"]),
                        val_cost=best["val_cost"])
            write_torch(self.path / "policy.pt", ckpt)


def config_diff(saved: dict[str, Any], wanted: dict[str, Any], prefix: str = "") -> list[str]:
    """One line ``"a.b: run dir has X, requested Y"`` per differing leaf of two nested dicts.

    A saved list equals a requested tuple with the same items (JSON has no tuples).
    """
    out = []
    for key in sorted(set(saved) | set(wanted)):
        a, b = saved.get(key), wanted.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_diff(a, b, f"{prefix}{key}.")
        elif a != b and not (isinstance(a, list) and tuple(a) == b):
            out.append(f"{prefix}{key}: run dir has {a!r}, requested {b!r}")
    return out
