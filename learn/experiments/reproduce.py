"""Drive the whole Table 1 reproduction, resumably, as pieces for
:mod:`octoolbox_learn.execution.executor`.

:func:`reproduction_pieces` lists the pieces: every (task, policy) pair's training
(``octoolbox_learn.dagger.run``, resuming an unfinished run), each evaluation cell of it and of the
experts (:func:`octoolbox_learn.experiments.sources.evaluation_pieces`), the write of every
``evaluation.json``.
:func:`reproduce` runs them on a backend (this process, ``jobs`` local workers or Ray) and
writes the report (:mod:`octoolbox_learn.experiments.report`). Every finished piece is skipped when
it is
called again, so the fifteen trainings can span several sittings.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from octoolbox_learn.names import PLANNING_POLICIES, PLANT_OF_TASK, POLICY_NAMES


def train_piece(config: Any, run_dir: str, *, log: Callable[[str], None],
                progress: bool) -> dict[str, Any]:
    """Train (or resume) one run as a piece; its best iteration and validation success."""
    from octoolbox_learn.dagger import run

    resume = (Path(run_dir) / "config.json").exists()
    result = run(config, run_dir, resume=resume, progress=progress, log=log)
    best = next((m for m in result.metrics if m["iteration"] == result.best_iteration), {})
    return {"best_iteration": result.best_iteration, "val_success": best.get("val_success")}


def _summary(reply: dict[str, Any]) -> str:
    success = reply["val_success"]
    rate = "-" if success is None else f"{success:.0%}"
    return f"best iteration {reply['best_iteration']}, validation success {rate}"


def overrides_for(policy: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` without the planner's fields (``policy.planner.*``) for a policy that
    does not plan, so one ``--set policy.planner.dtype=bfloat16`` serves a whole reproduction."""
    if policy in PLANNING_POLICIES:
        return dict(overrides)
    return {k: v for k, v in overrides.items() if not k.startswith("policy.planner.")}


def reproduction_pieces(
    out: str | os.PathLike,
    preset: str = "quick",
    tasks: Sequence[str] = ("circle", "fig8", "swingup"),
    policies: Sequence[str] = POLICY_NAMES,
    trials: int = 128,
    seed: int = 0,
    device: str = "cpu",
    overrides: dict[str, Any] | None = None,
) -> tuple[list[Any], list[Path]]:
    """The pieces of the reproduction under ``out``, and its evaluation files in report order.

    Trainings come first, by policy in the order of ``POLICY_NAMES`` (PI-Net, the
    longest, first: docs/reproduction.md's wall times), then the experts' cells, then the
    runs' cells, which need their training. Arguments as :func:`reproduce`.
    """
    from octoolbox.protocol.tasks import find_task, make_task
    from octoolbox_learn.config import resolve
    from octoolbox_learn.execution.executor import Piece
    from octoolbox_learn.experiments.sources import (
        SourceSpec,
        evaluation_pieces,
        protocol_perturbations,
    )
    from octoolbox_learn.rundir import RunDir

    out = Path(out)
    trainings, experts, evaluations, files = [], [], [], []
    for name in tasks:
        plant, task_name = find_task(name)
        built = make_task(plant, task_name)
        # the paper's tasks keep their short names (the committed layout)
        label = task_name if PLANT_OF_TASK.get(task_name) == plant else f"{plant}-{task_name}"
        perts, sweep = protocol_perturbations(built)
        expert_file = out / "experts" / label / "evaluation.json"
        experts += evaluation_pieces(f"expert {task_name}", SourceSpec(
            "expert", plant=plant, task=task_name, seed=seed), expert_file, perts, trials,
            seed, sweep)
        files.append(expert_file)
        for policy in policies:
            run_dir = out / "runs" / f"{label}-{policy}"
            config = resolve(plant, built, policy, preset, seed=seed, device=device,
                             overrides=overrides_for(policy, overrides or {}))
            train = f"train {label}-{policy}"
            trainings.append((policy, Piece(
                train, train_piece, (config, str(run_dir)), gpu=device == "cuda",
                done=lambda config=config, run_dir=run_dir: RunDir(run_dir).is_complete(config),
                finish=_summary)))
            eval_file = run_dir / "evaluation.json"
            evaluations += evaluation_pieces(
                f"{task_name}-{policy}", SourceSpec("run", run_dir=str(run_dir)), eval_file,
                perts, trials, seed, sweep, needs=(train,))
            files.append(eval_file)
    order = {p: i for i, p in enumerate(POLICY_NAMES)}
    trainings.sort(key=lambda pair: order.get(pair[0], len(order)))
    return [piece for _, piece in trainings] + experts + evaluations, files


def reproduce(
    out: str | os.PathLike,
    preset: str = "quick",
    tasks: Sequence[str] = ("circle", "fig8", "swingup"),
    policies: Sequence[str] = POLICY_NAMES,
    trials: int = 128,
    seed: int = 0,
    device: str = "cpu",
    overrides: dict[str, int] | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
    jobs: int = 1,
    ray: str | None = None,
) -> Path:
    """Train, evaluate and report every (task, policy) pair; resumable piece by piece.

    ``tasks`` are ``PLANT/TASK`` or task names one plant alone has
    (:func:`octoolbox.protocol.tasks.find_task`; the paper's ``circle``, ``fig8``, ``swingup``);
    ``overrides`` ``{"SECTION.FIELD": value}`` for every run (:func:`overrides_for`). ``jobs``
    local worker processes (1: in this process) or, with ``ray`` (an address,
    :func:`octoolbox_learn.execution.cluster.connect`), Ray tasks run the pieces; the results are
    the same.

    Layout: ``OUT/runs/TASK-POLICY/`` (an ``octool imitate`` run directory with its
    ``evaluation.json``), ``OUT/experts/TASK/evaluation.json``, ``OUT/report/report.md``.
    A finished run (:meth:`octoolbox_learn.rundir.RunDir.is_complete`), a finished
    cell and an existing evaluation file are not redone. Returns the report path.

    Raises
    ------
    octoolbox_learn.execution.executor.PieceFailures
        After every other piece ran, if a piece failed (no report is written then).
    """
    from octoolbox_learn.execution.executor import execute, make_backend
    from octoolbox_learn.experiments.report import load_evaluation, write_report

    pieces, files = reproduction_pieces(out, preset, tasks, policies, trials, seed, device,
                                        overrides)
    execute(pieces, make_backend(jobs, ray, log, progress), log)
    return write_report([load_evaluation(f) for f in files], Path(out) / "report")
