"""The aggregated DAgger dataset: episodes of visited states and control sequences.

Every visited state is stored with the expert's sequence (the label) and the
sequence the learner was given there (its warm start: the augmented state of
MPC-DAgger). Episodes keep their time order, so the recurrent policy trains
on whole episodes; steps after a divergence are marked invalid. Arrays::

    states   (E, T, n)      float32   the learner's input at x_t: the state (n = nx), or
                                      with PolicyConfig.reference_preview the state and
                                      its previewed reference (n = nx + n_reference);
                                      NaN where invalid
    expert   (E, T, H, nu)  float32   the expert's plan at x_t
    learner  (E, T, H, nu)  float32   the learner's input sequence at x_t (0 for
                                      policies without one)
    valid    (E, T)         bool
    iteration (E,)          int32     the DAgger iteration that collected it

Saved as one ``.npz`` written to a temporary file and renamed, so a file on
disk is always complete.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import torch

from octoolbox.simulation import save_npz
from octoolbox_learn.runfiles import RunFileError, read_npz

FIELDS = ("states", "expert", "learner", "valid", "iteration")


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Episodes of (state, learner sequence, expert sequence); see the module docstring."""

    states: np.ndarray
    expert: np.ndarray
    learner: np.ndarray
    valid: np.ndarray
    iteration: np.ndarray

    def __post_init__(self) -> None:
        E, T = self.valid.shape
        shapes = {
            "states": (E, T), "expert": (E, T), "learner": (E, T), "iteration": (E,),
        }
        for name, lead in shapes.items():
            arr = getattr(self, name)
            if arr.shape[: len(lead)] != lead:
                raise ValueError(
                    f"Dataset.{name} must start with shape {lead}; got {arr.shape}"
                )
        if self.expert.shape != self.learner.shape or self.expert.ndim != 4:
            raise ValueError(
                f"Dataset.expert and .learner must both be (E, T, H, nu); got "
                f"{self.expert.shape} and {self.learner.shape}"
            )

    @classmethod
    def empty(cls, steps: int, nx: int, horizon: int, nu: int) -> Dataset:
        """A dataset with no episodes."""
        return cls(
            np.zeros((0, steps, nx), np.float32),
            np.zeros((0, steps, horizon, nu), np.float32),
            np.zeros((0, steps, horizon, nu), np.float32),
            np.zeros((0, steps), bool),
            np.zeros(0, np.int32),
        )

    def __len__(self) -> int:
        """Number of episodes."""
        return int(self.valid.shape[0])

    @property
    def size(self) -> int:
        """Number of valid (state, label) pairs."""
        return int(self.valid.sum())

    def concat(self, other: Dataset) -> Dataset:
        """Episodes of ``self`` followed by those of ``other`` (aggregation)."""
        return Dataset(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in FIELDS))

    def truncated(self, keep: np.ndarray) -> Dataset:
        """Each episode cut at its first step where ``keep (E, T)`` is false.

        That step and every later one become invalid (states NaN), so an episode
        that left the region of interest contributes only its prefix.
        """
        keep = np.asarray(keep, bool)
        if keep.shape != self.valid.shape:
            raise ValueError(f"keep must have shape {self.valid.shape}; got {keep.shape}")
        valid = self.valid & np.logical_and.accumulate(keep, axis=1)
        states = np.where(valid[..., None], self.states, np.nan).astype(self.states.dtype)
        return dataclasses.replace(self, states=states, valid=valid)

    def upto(self, iteration: int) -> Dataset:
        """The episodes collected at iterations ``<= iteration``."""
        keep = self.iteration <= iteration
        return Dataset(*(getattr(self, f)[keep] for f in FIELDS))

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temporary file, then ``os.replace``)."""
        return save_npz(path, **{f: getattr(self, f) for f in FIELDS})

    @classmethod
    def load(cls, path: str | os.PathLike) -> Dataset:
        """Read a saved dataset; :class:`octoolbox_learn.runfiles.RunFileError` names a damaged
        file."""
        try:
            return cls(**read_npz(path, FIELDS))
        except ValueError as exc:
            if isinstance(exc, RunFileError):
                raise
            raise RunFileError(f"{str(path)!r} is not a dataset of this toolbox: {exc}") from None

    # -- views for the policies (torch, float32) ---------------------------------------
    def steps(self, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        """Valid steps flattened: ``states (N, nx)``, ``expert``/``learner (N, H, nu)``."""
        m = self.valid
        return {
            "states": _tensor(self.states[m], device),
            "expert": _tensor(self.expert[m], device),
            "learner": _tensor(self.learner[m], device),
        }

    def episodes(self, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        """Whole episodes (invalid steps zeroed): the arrays above plus ``valid (E, T)``."""
        v = self.valid
        return {
            "states": _tensor(np.where(v[..., None], self.states, 0.0), device),
            "expert": _tensor(np.where(v[..., None, None], self.expert, 0.0), device),
            "valid": torch.as_tensor(v, device=device),
        }


def _tensor(a: np.ndarray, device: str | torch.device) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(a, np.float32), device=device)
