"""Evaluation sources: a trained run or an expert, evaluated over perturbations, resumably.

:func:`run_source` and :func:`expert_source` turn a trained run directory or an expert into
``(task, make_controller, description)``; :func:`evaluate_source` produces the content of an
``evaluation.json`` (one cell per perturbation, an optional sweep) in this process, keeping
finished cells in a partial file so that an interrupted evaluation resumes;
:func:`evaluation_pieces` does the same as pieces for :mod:`octoolbox_learn.execution.executor`
(one per cell,
run anywhere, merged by the driver). :func:`protocol_perturbations` gives the protocol's
perturbations and sweep of a task (``docs/protocol.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from octoolbox.protocol.evaluation import CellResult, evaluate, evaluation_header
from octoolbox.protocol.perturbations import Perturbation, parse_perturbations
from octoolbox.protocol.tasks import Task, make_task
from octoolbox_learn.runfiles import RunFileError, read_json, write_json

# The paper's sweeps: which parameter is swept on which task.
SWEEP_SPECS = {"fig8": "mass=1.0:1.5:0.05", "swingup": "pole_length=0.3:0.8:0.05"}


def machine_description() -> dict[str, str]:
    """What an evaluation's numbers depend on beyond its inputs: CPU, library versions.

    Float32 kernels round differently on different CPU types (vector width), and a
    swing-up amplifies the difference, so numbers reproduce exactly only on the same
    kind of machine; ``cpu_flags`` is a short hash of the CPU's feature flags.
    ``pinet_rollout`` (and ``pinet_train``), where PI-Net planned (trained) since the last
    description (an evaluation cell's is made when the cell ends): the rollout's paths,
    :func:`octoolbox_learn.policies.pinet.pop_rollout_paths` (``"c"`` the compiled kernel,
    ``"torch"`` the torch rollout).
    """
    import casadi
    import numpy
    import torch

    from octoolbox.lowering.compile import cpu_info

    info = cpu_info()
    model = info.get("model name") or platform.processor() or platform.machine()
    flags = info.get("flags") or info.get("Features", "")
    from octoolbox_learn.policies.pinet import pop_rollout_paths

    description = {"cpu": model, "cpu_flags": hashlib.sha256(flags.encode()).hexdigest()[:12],
                   "python": platform.python_version(), "torch": torch.__version__,
                   "numpy": numpy.__version__, "casadi": casadi.__version__}
    description.update(pop_rollout_paths())
    return description


def run_source(
    run_dir: str | os.PathLike, samples: int | None = None, iterations: int | None = None,
    rollout_dtype: str | None = None, device: str | None = None,
) -> tuple[Task, Callable[[int], Any], dict[str, Any]]:
    """The task, a controller factory ``make(trials)`` and a description of a trained run.

    ``samples``/``iterations`` set PI-Net's ``K``/``U`` at test time, ``rollout_dtype``
    its planner's precision (one of ``ROLLOUT_DTYPES``; default: the run's own). Raises
    ``ValueError`` when they are given for another policy or are not allowed values.
    ``device`` (``"cpu"`` or ``"cuda"``, default the CPU) is where the policy runs; the plant
    is simulated on the CPU either way. PI-Net's noise is drawn on that device, so a CUDA
    evaluation's trials are not the CPU's draws (its source records the device).
    """
    import torch

    from octoolbox_learn.controllers import PolicyController
    from octoolbox_learn.policies import load_policy
    from octoolbox_learn.policies.base import ROLLOUT_DTYPES, check_antithetic_samples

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
    planner = policy.config.planner
    if (samples or iterations or rollout_dtype) and planner is None:
        raise ValueError(f"the planner's K/U and dtype apply to runs of a planning policy "
                         f"(PI-Net) only; this run is {policy.config.name!r}")
    if samples:
        check_antithetic_samples(planner.antithetic, samples)
    if rollout_dtype:
        if rollout_dtype not in ROLLOUT_DTYPES:
            raise ValueError(f"planner dtype {rollout_dtype!r} is not allowed; allowed: "
                             + ", ".join(ROLLOUT_DTYPES))
        policy.config = dataclasses.replace(
            policy.config, planner=dataclasses.replace(planner, dtype=rollout_dtype))

    if device not in (None, "cpu", "cuda"):
        raise ValueError(f"device {device!r} is not allowed; allowed: cpu, cuda")
    device = None if device == "cpu" else device  # the default: recorded as no device
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda': no CUDA device is available to torch")

    def make(trials: int) -> Any:
        return PolicyController(policy, samples=samples, iterations=iterations, task=task,
                                device=device)

    source = {"kind": "policy", "policy": policy.config.name, "run_dir": str(run_dir),
              "algo": config.get("dagger", {}).get("algo"), "K": samples, "U": iterations}
    for key, value in (("rollout_dtype", rollout_dtype), ("device", device)):
        if value:  # absent when the run's own, so earlier evaluation files still match
            source[key] = value
    return task, make, source


def expert_source(
    plant: str, task_name: str | None = None, controller: str | None = None, seed: int = 0
) -> tuple[Task, Callable[[int], Any], dict[str, Any]]:
    """Like :func:`run_source` for the task's expert (nominal model)."""
    from octoolbox.protocol.experts import build_trial_controllers, default_controller

    task = make_task(plant, task_name)
    controller = controller or default_controller(task)

    def make(trials: int) -> Any:
        return build_trial_controllers(task, controller, trials, seed=seed)

    return task, make, {"kind": "expert", "policy": "expert", "controller": controller}


def evaluate_cell(
    task: Task,
    make: Callable[[int], Any],
    perturbation: Perturbation,
    trials: int,
    seed: int,
    log: Callable[[str], None] | None = None,
    progress: bool = True,
) -> CellResult:
    """One cell: ``trials`` seeded trials of ``make(trials)`` under ``perturbation``, one batch.

    The trials' seeds come from ``seed`` alone, so a cell gives the same result wherever
    and in whichever order it runs. ``log`` gets one line with the cell's result;
    ``progress`` shows a tqdm bar.
    """
    from tqdm import tqdm

    start = time.perf_counter()
    with tqdm(total=task.steps, desc=f"{task.name} {perturbation.label}",
              disable=not progress, leave=False) as bar:
        cell = evaluate(task, make(trials), perturbation, trials=trials, seed=seed,
                        progress=bar.update)
    if log:
        seconds = time.perf_counter() - start
        log(f"  {perturbation.label:<18} {cell.success_percent:6.1f} %  ({seconds:.1f} s)")
    return cell


def sweep_perturbations(name: str, values: Sequence[float]) -> list[Perturbation]:
    """The points of a sweep of parameter ``name``, labelled ``name=value``."""
    return [Perturbation(f"{name}={v:g}", params={name: float(v)}) for v in values]


class EvaluationRecord:
    """The driver's record of one evaluation: finished cells, kept in a partial file.

    The driver is the only writer of ``partial`` (``evaluation.partial.json``; cells
    evaluated in parallel return their results to it), and writes it atomically after
    every finished cell, so an interrupted evaluation keeps every finished cell. Cells in
    it from an earlier call with the same header (source, task, trials, seed) count as
    finished. ``header`` is a callable because a run's header needs the trained run.
    """

    def __init__(self, header: Callable[[], dict[str, Any]], partial: Path | None) -> None:
        self._header_fn, self.partial = header, partial
        self._header: dict[str, Any] | None = None
        self.saved: dict[str, dict[str, Any]] = {"cells": {}, "sweep": {}, "seconds": {},
                                                 "machines": {}}

    def header(self, log: Callable[[str], None] | None = None) -> dict[str, Any]:
        if self._header is None:
            self._header = json.loads(json.dumps(self._header_fn()))
            if self.partial is not None and self.partial.exists():
                try:
                    earlier = json.loads(self.partial.read_text())
                except (OSError, ValueError):
                    earlier = {}
                if isinstance(earlier, dict) and earlier.get("header") == self._header:
                    for key in self.saved:
                        self.saved[key] = dict(earlier.get(key, {}))
                    if log:
                        log(f"resuming from {self.partial}: "
                            f"{len(self.saved['cells']) + len(self.saved['sweep'])} "
                            "cells finished earlier")
        return self._header

    def has(self, group: str, label: str) -> bool:
        """Whether cell ``label`` of ``group`` (``"cells"`` or ``"sweep"``) is finished."""
        self.header()
        return label in self.saved[group]

    def keep(self, group: str, cell: CellResult, seconds: float,
             machine: dict[str, str]) -> None:
        """Record a finished cell (and write the partial file)."""
        header = self.header()
        self.saved[group][cell.label] = cell.as_dict()
        self.saved["seconds"][f"{group}/{cell.label}"] = seconds
        self.saved["machines"][f"{group}/{cell.label}"] = machine
        if self.partial is not None:
            write_json(self.partial, {"header": header, **self.saved})

    def result(self, labels: Sequence[str],
               sweep: tuple[str, Sequence[float]] | None = None) -> dict[str, Any]:
        """The content of ``evaluation.json``: every cell, in the order given.

        ``machine`` is the evaluating machine's description, or, when cells ran on
        different kinds of machine, one description per cell (``"group/label"``).
        ``seconds`` is the sum of the cells' wall times.
        """
        header = self.header()
        keys = [f"cells/{label}" for label in labels]
        result: dict[str, Any] = {**header, "cells": [self.saved["cells"][k] for k in labels]}
        if sweep is not None:
            name, values = sweep
            sweep_labels = [p.label for p in sweep_perturbations(name, values)]
            keys += [f"sweep/{label}" for label in sweep_labels]
        here = None
        machines = []
        for key in keys:
            if key not in self.saved["machines"]:
                here = here or machine_description()  # kept by an older version: this one
            machines.append(self.saved["machines"].get(key, here))
        same = all(m == machines[0] for m in machines)
        result["machine"] = machines[0] if same else dict(zip(keys, machines, strict=True))
        if sweep is not None:
            result["sweep"] = {"name": name, "values": [float(v) for v in values],
                               "cells": [self.saved["sweep"][k] for k in sweep_labels]}
        result["seconds"] = sum(float(self.saved["seconds"].get(k, 0.0)) for k in keys)
        return result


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
    """The content of ``evaluation.json`` for one source on its task, in this process.

    With ``partial`` (a file path), every finished cell is written there atomically, and
    cells already in it from an interrupted call with the same source, task, trials and
    seed are not evaluated again; the caller removes it once the result is saved.
    (:func:`evaluation_pieces` does the same as pieces for
    :mod:`octoolbox_learn.execution.executor`.)
    """
    header = evaluation_header(task.plant.name, task.name, source, trials, seed)
    record = EvaluationRecord(lambda: header, partial)
    record.header(log)
    groups = [("cells", list(perturbations))]
    if sweep is not None:
        groups.append(("sweep", sweep_perturbations(*sweep)))
    for group, perts in groups:
        for pert in perts:
            if record.has(group, pert.label):
                if log:
                    rate = 100 * record.saved[group][pert.label]["success_rate"]
                    log(f"  {pert.label:<18} {rate:6.1f} %  (finished earlier)")
                continue
            start = time.perf_counter()
            cell = evaluate_cell(task, make, pert, trials, seed, log, log is not None)
            record.keep(group, cell, time.perf_counter() - start, machine_description())
    return record.result([p.label for p in perturbations], sweep)


# ============================================================================ as pieces
@dataclasses.dataclass(frozen=True)
class SourceSpec:
    """What to evaluate, in a form any worker can rebuild: a trained run or an expert.

    ``kind`` is ``"run"`` (``run_dir``; PI-Net's test-time ``samples`` K,
    ``iterations`` U and ``rollout_dtype``; ``device``) or ``"expert"`` (``plant``,
    ``task``, ``controller``, ``seed``).
    """

    kind: str
    run_dir: str | None = None
    samples: int | None = None
    iterations: int | None = None
    rollout_dtype: str | None = None
    device: str | None = None
    plant: str | None = None
    task: str | None = None
    controller: str | None = None
    seed: int = 0

    def build(self) -> tuple[Task, Callable[[int], Any], dict[str, Any]]:
        """``(task, make, source)`` of :func:`run_source` / :func:`expert_source`, cached
        per process (a run's cache entry is keyed by its ``policy.pt``'s size and time)."""
        stamp = None
        if self.kind == "run":
            policy = Path(self.run_dir) / "policy.pt"
            if policy.exists():
                st = policy.stat()
                stamp = (st.st_size, st.st_mtime_ns)
        return _build_source(self, stamp)


@functools.lru_cache(maxsize=8)
def _build_source(spec: SourceSpec, stamp: Any) -> tuple[Task, Callable[[int], Any], dict]:
    if spec.kind == "run":
        return run_source(spec.run_dir, spec.samples, spec.iterations, spec.rollout_dtype,
                          spec.device)
    if spec.kind == "expert":
        return expert_source(spec.plant, spec.task, spec.controller, spec.seed)
    raise ValueError(f"unknown source kind {spec.kind!r}; allowed: 'run', 'expert'")


def source_header(spec: SourceSpec, trials: int, seed: int) -> dict[str, Any]:
    """The header of the source's ``evaluation.json`` (format, plant, task, source, trials,
    seed: :func:`octoolbox.protocol.evaluation.evaluation_header`)."""

    task, _, source = spec.build()
    return evaluation_header(task.plant.name, task.name, source, trials, seed)


def cell_piece(spec: SourceSpec, perturbation: Perturbation, trials: int, seed: int, *,
               log: Callable[[str], None], progress: bool) -> dict[str, Any]:
    """One evaluation cell as a piece: the cell, its wall time [s] and machine."""
    task, make, _ = spec.build()
    start = time.perf_counter()
    cell = evaluate_cell(task, make, perturbation, trials, seed, None, progress)
    return {"cell": cell, "seconds": time.perf_counter() - start,
            "machine": machine_description()}


def evaluation_pieces(
    name: str,
    spec: SourceSpec,
    path: Path,
    perturbations: Sequence[Perturbation],
    trials: int,
    seed: int,
    sweep: tuple[str, Sequence[float]] | None = None,
    needs: tuple[str, ...] = (),
    keep_existing: bool = True,
) -> list[Any]:
    """The pieces (:class:`octoolbox_learn.execution.executor.Piece`) of one evaluation into
    ``path``.

    One piece per cell and per sweep point (``evaluate NAME LABEL``, ``evaluate NAME sweep
    LABEL``), each needing ``needs``, whose results the driver keeps in
    ``evaluation.partial.json`` beside ``path``; then ``write PATH`` in the driver, which
    writes ``evaluation.json`` and removes the partial file. Pieces already finished (the
    cell is in the partial file, or, with ``keep_existing``, the file exists) are skipped.
    """
    from octoolbox_learn.execution.executor import Piece

    partial = path.parent / "evaluation.partial.json"
    record = EvaluationRecord(lambda: source_header(spec, trials, seed), partial)
    groups = [("cells", "", list(perturbations))]
    if sweep is not None:
        groups.append(("sweep", "sweep ", sweep_perturbations(*sweep)))
    pieces = []
    for group, prefix, perts in groups:
        unique = {pert.label: pert for pert in perts}  # a label given twice is one cell
        for pert in unique.values():
            def keep(reply: dict[str, Any], group: str = group) -> str:
                cell = reply["cell"]
                record.keep(group, cell, reply["seconds"], reply["machine"])
                cost = "-" if not cell.successes else f"{cell.cost_mean:.1f}"
                return f"{cell.success_percent:.1f} %, cost {cost}"

            pieces.append(Piece(
                f"evaluate {name} {prefix}{pert.label}", cell_piece,
                (spec, pert, trials, seed), needs,
                done=lambda group=group, label=pert.label: (keep_existing and path.exists())
                or record.has(group, label),
                finish=keep))

    def write(*, log: Callable[[str], None], progress: bool) -> None:
        write_json(path, record.result([p.label for p in perturbations], sweep))
        partial.unlink(missing_ok=True)

    pieces.append(Piece(f"write {path}", write, needs=tuple(p.name for p in pieces),
                        on_driver=True, done=lambda: keep_existing and path.exists()))
    return pieces


def protocol_perturbations(task: Task) -> tuple[list[Perturbation], tuple | None]:
    """The protocol's perturbations of ``task`` and its sweep (``None`` if it has none)."""
    from octoolbox.protocol.perturbations import parse_sweep

    perts = parse_perturbations(",".join(task.protocol_perturbations), task)
    spec = SWEEP_SPECS.get(task.name)
    return perts, (parse_sweep(spec, task) if spec else None)
