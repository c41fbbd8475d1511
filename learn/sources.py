"""Evaluation sources: a trained run or an expert, evaluated over perturbations, resumably.

:func:`run_source` and :func:`expert_source` turn a trained run directory or an expert into
``(task, make_controller, description)``; :func:`evaluate_source` produces the content of an
``evaluation.json`` (one cell per perturbation, an optional sweep), keeping finished cells in a
partial file so that an interrupted evaluation resumes; :func:`write_protocol_evaluation` does
it over the protocol's perturbations and sweep (``docs/protocol.md``).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from learn.paper import PERTURBATIONS
from learn.runfiles import RunFileError, read_json, write_json
from octoolbox.evaluation import CellResult, evaluate
from octoolbox.perturbations import Perturbation, parse_perturbations
from octoolbox.tasks import Task, make_task

# The paper's sweeps: which parameter is swept on which task.
SWEEP_SPECS = {"fig8": "mass=1.0:1.5:0.05", "swingup": "pole_length=0.3:0.8:0.05"}


def machine_description() -> dict[str, str]:
    """What an evaluation's numbers depend on beyond its inputs: CPU, library versions.

    Float32 kernels round differently on different CPU types (vector width), and a
    swing-up amplifies the difference, so numbers reproduce exactly only on the same
    kind of machine; ``cpu_flags`` is a short hash of the CPU's feature flags.
    """
    import casadi
    import numpy
    import torch

    from octoolbox.compile import cpu_info

    info = cpu_info()
    model = info.get("model name") or platform.processor() or platform.machine()
    flags = info.get("flags") or info.get("Features", "")
    return {"cpu": model, "cpu_flags": hashlib.sha256(flags.encode()).hexdigest()[:12],
            "python": platform.python_version(), "torch": torch.__version__,
            "numpy": numpy.__version__, "casadi": casadi.__version__}


def run_source(
    run_dir: str | os.PathLike, samples: int | None = None, iterations: int | None = None
) -> tuple[Task, Callable[[int], Any], dict[str, Any]]:
    """The task, a controller factory ``make(trials)`` and a description of a trained run.

    ``samples``/``iterations`` set PI-Net's ``K``/``U`` at test time.
    """
    from learn.controllers import PolicyController
    from learn.policies import load_policy

    run_dir = Path(run_dir)
    config_path, policy_path = run_dir / "config.json", run_dir / "policy.pt"
    hint = "a run directory (octool imitate --out) holds config.json and policy.pt"
    for path in (config_path, policy_path):
        if not path.exists():
            raise FileNotFoundError(f"{str(path)!r} does not exist; {hint}")
    config = read_json(config_path, hint)
    for key in ("plant", "task"):
        if not isinstance(config, dict) or key not in config:
            raise RunFileError(f"{str(config_path)!r} is not a run configuration: no {key!r}")
    task = make_task(config["plant"], config["task"])
    policy = load_policy(policy_path)
    if (samples or iterations) and policy.config.name != "pinet":
        raise ValueError(f"K/U apply to PI-Net runs only; this run is {policy.config.name!r}")

    def make(trials: int) -> Any:
        return PolicyController(policy, samples=samples, iterations=iterations)

    source = {"kind": "policy", "policy": policy.config.name, "run_dir": str(run_dir),
              "algo": config.get("dagger", {}).get("algo"), "K": samples, "U": iterations}
    return task, make, source


def expert_source(
    plant: str, task_name: str | None = None, controller: str | None = None, seed: int = 0
) -> tuple[Task, Callable[[int], Any], dict[str, Any]]:
    """Like :func:`run_source` for the task's expert (nominal model)."""
    from octoolbox.experts import build_trial_controllers, default_controller

    task = make_task(plant, task_name)
    controller = controller or default_controller(task)

    def make(trials: int) -> Any:
        return build_trial_controllers(task, controller, trials, seed=seed)

    return task, make, {"kind": "expert", "policy": "expert", "controller": controller}


def evaluate_cells(
    task: Task,
    make: Callable[[int], Any],
    perturbations: Sequence[Perturbation],
    trials: int,
    seed: int,
    log: Callable[[str], None] | None = None,
    done: dict[str, dict[str, Any]] | None = None,
    on_cell: Callable[[CellResult], None] | None = None,
) -> list[CellResult]:
    """One :class:`CellResult` per perturbation, each ``trials`` seeded trials in one batch.

    ``done`` maps labels to cells (``CellResult.as_dict``) finished earlier, which are
    taken as they are; ``on_cell`` is called after every newly evaluated cell.
    """
    from tqdm import tqdm

    cells = []
    for pert in perturbations:
        if done and pert.label in done:
            cells.append(CellResult.from_dict(done[pert.label]))
            if log:
                log(f"  {pert.label:<18} {cells[-1].success_percent:6.1f} %  (finished earlier)")
            continue
        start = time.perf_counter()
        with tqdm(total=task.steps, desc=f"{task.name} {pert.label}", disable=log is None,
                  leave=False) as bar:
            cell = evaluate(task, make(trials), pert, trials=trials, seed=seed,
                            progress=bar.update)
        if log:
            seconds = time.perf_counter() - start
            log(f"  {pert.label:<18} {cell.success_percent:6.1f} %  ({seconds:.1f} s)")
        cells.append(cell)
        if on_cell:
            on_cell(cell)
    return cells


def evaluate_source(
    task: Task,
    make: Callable[[int], Any],
    source: dict[str, Any],
    perturbations: Sequence[Perturbation],
    trials: int = 128,
    seed: int = 0,
    sweep: tuple[str, Sequence[float]] | None = None,
    log: Callable[[str], None] | None = None,
    partial: Path | None = None,
) -> dict[str, Any]:
    """The content of ``evaluation.json`` for one source on its task.

    With ``partial`` (a file path), every finished cell is written there atomically, and
    cells already in it from an interrupted call with the same source, task, trials and
    seed are not evaluated again; the caller removes it once the result is saved.
    """
    start = time.perf_counter()
    header = {"plant": task.plant.name, "task": task.name, "source": source,
              "trials": trials, "seed": seed}
    saved: dict[str, Any] = {"cells": {}, "sweep": {}}
    if partial is not None and partial.exists():
        try:
            earlier = json.loads(partial.read_text())
        except (OSError, ValueError):
            earlier = {}
        if earlier.get("header") == json.loads(json.dumps(header)):
            saved = {"cells": earlier.get("cells", {}), "sweep": earlier.get("sweep", {})}
            if log:
                log(f"resuming from {partial}: {len(saved['cells']) + len(saved['sweep'])} "
                    "cells finished earlier")

    def keeper(group: str) -> Callable[[CellResult], None] | None:
        if partial is None:
            return None

        def keep(cell: CellResult) -> None:
            saved[group][cell.label] = cell.as_dict()
            write_json(partial, {"header": header, **saved})

        return keep

    cells = evaluate_cells(task, make, perturbations, trials, seed, log, saved["cells"],
                           keeper("cells"))
    result: dict[str, Any] = {
        **header, "cells": [c.as_dict() for c in cells], "machine": machine_description(),
    }
    if sweep is not None:
        name, values = sweep
        perts = [Perturbation(f"{name}={v:g}", params={name: float(v)}) for v in values]
        sweep_cells = evaluate_cells(task, make, perts, trials, seed, log, saved["sweep"],
                                     keeper("sweep"))
        result["sweep"] = {"name": name, "values": [float(v) for v in values],
                           "cells": [c.as_dict() for c in sweep_cells]}
    result["seconds"] = time.perf_counter() - start
    return result


def write_protocol_evaluation(path: Path, task, make, source, trials, seed, log) -> None:
    """Evaluate over the task's protocol perturbations (and sweep) into ``path``, resumably.

    Finished cells are kept in ``evaluation.partial.json`` beside ``path`` until it is written.
    """
    from octoolbox.perturbations import parse_sweep

    perts = parse_perturbations(",".join(PERTURBATIONS[task.name]), task)
    spec = SWEEP_SPECS.get(task.name)
    sweep = parse_sweep(spec, task) if spec else None
    partial = path.parent / "evaluation.partial.json"
    write_json(path, evaluate_source(task, make, source, perts, trials, seed, sweep, log,
                                     partial=partial))
    partial.unlink(missing_ok=True)
