"""Run-directory files: atomic writes, and reads that name the file when it is damaged.

Every file of a run (``config.json``, ``metrics.jsonl``, ``policy.pt``, ``state.pt``,
``dataset.npz``, ``evaluation.json``) is written through :func:`atomic_write`, so a killed
job leaves the old file or the new one, never half of one; and read through the readers
below, which turn a missing, truncated, corrupt or tampered file into a :class:`RunFileError`
naming the file and what is wrong. Checkpoints are read with ``weights_only=True``: a pickle
that would run code is refused, never executed.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from octoolbox.files import atomic_write


class RunFileError(ValueError):
    """A run file is missing or cannot be read; the message names the file."""


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` atomically."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as indented JSON atomically."""
    write_text(path, json.dumps(data, indent=2) + "\n")


def write_torch(path: str | os.PathLike, obj: Any) -> None:
    """``torch.save`` atomically."""
    import torch

    atomic_write(path, lambda tmp: torch.save(obj, tmp))


def first_line(exc: BaseException) -> str:
    """The first line of ``exc``'s message (at most 300 characters), or its type's name."""
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__


def _damaged(path: Path, what: str, exc: BaseException) -> RunFileError:
    return RunFileError(f"{str(path)!r} is damaged or not {what}: {first_line(exc)}")


def _existing(path: str | os.PathLike, hint: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"{str(path)!r} does not exist{'; ' + hint if hint else ''}")
    return path


def read_json(path: str | os.PathLike, hint: str = "") -> Any:
    """The JSON content of ``path``; :class:`RunFileError` if missing or not JSON."""
    path = _existing(path, hint)
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise _damaged(path, "a JSON file", exc) from None


def read_jsonl(path: str | os.PathLike, hint: str = "") -> list[Any]:
    """One JSON value per non-empty line of ``path``; the error names the line."""
    path = _existing(path, hint)
    rows = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise _damaged(path, "a JSON-lines file", exc) from None
    for number, line in enumerate(lines, 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except ValueError as exc:
                raise _damaged(path, f"a JSON-lines file (line {number})", exc) from None
    return rows


def read_torch(path: str | os.PathLike, map_location: Any = "cpu", hint: str = "") -> Any:
    """``torch.load(path, weights_only=True)``; :class:`RunFileError` if missing, truncated or
    holding anything but tensors and plain types (a pickle that would run code is refused)."""
    import torch

    path = _existing(path, hint)
    try:
        with warnings.catch_warnings():  # torch warns about foreign pickle protocols first
            warnings.simplefilter("ignore", UserWarning)
            return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise _damaged(path, "a torch checkpoint of this toolbox", exc) from None


def read_npz(path: str | os.PathLike, keys: tuple[str, ...], hint: str = "") -> dict[str, Any]:
    """Arrays ``keys`` of the ``.npz`` file ``path`` (no pickles); errors name the file."""
    path = _existing(path, hint)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise RunFileError(f"{str(path)!r} lacks the arrays {missing}")
            return {k: data[k] for k in keys}
    except RunFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile, numpy and OS errors alike
        raise _damaged(path, "an .npz array file", exc) from None
