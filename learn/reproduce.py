"""Drive the whole Table 1 reproduction, resumably, as pieces for :mod:`learn.executor`.

:func:`reproduction_pieces` lists the pieces: every (task, policy) pair's training
(``learn.dagger.run``, resuming an unfinished run), each evaluation cell of it and of the
experts (:func:`learn.sources.evaluation_pieces`), the write of every ``evaluation.json``.
:func:`reproduce` runs them on a backend (this process, ``jobs`` local workers or Ray) and
writes the report (:mod:`learn.report`). Every finished piece is skipped when it is called
again, so the fifteen trainings can span several sittings.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from learn.names import PLANT_OF_TASK, POLICY_NAMES


def train_piece(config: Any, run_dir: str, *, log: Callable[[str], None],
                progress: bool) -> dict[str, Any]:
    """Train (or resume) one run as a piece; its best iteration and validation success."""
    from learn.dagger import run

    resume = (Path(run_dir) / "config.json").exists()
    result = run(config, run_dir, resume=resume, progress=progress, log=log)
    best = next((m for m in result.metrics if m["iteration"] == result.best_iteration), {})
    return {"best_iteration": result.best_iteration, "val_success": best.get("val_success")}


def _summary(reply: dict[str, Any]) -> str:
    success = reply["val_success"]
    rate = "-" if success is None else f"{success:.0%}"
    return f"best iteration {reply['best_iteration']}, validation success {rate}"


def reproduction_pieces(
    out: str | os.PathLike,
    preset: str = "quick",
    tasks: Sequence[str] = ("circle", "fig8", "swingup"),
    policies: Sequence[str] = POLICY_NAMES,
    trials: int = 128,
    seed: int = 0,
    device: str = "cpu",
    overrides: dict[str, int] | None = None,
    pinet_rollout_dtype: str | None = None,
) -> tuple[list[Any], list[Path]]:
    """The pieces of the reproduction under ``out``, and its evaluation files in report order.

    Trainings come first, by policy in the order of ``POLICY_NAMES`` (PI-Net, the
    longest, first: docs/reproduction.md's wall times), then the experts' cells, then the
    runs' cells, which need their training. Arguments as :func:`reproduce`.
    """
    from learn.executor import Piece
    from learn.presets import resolve
    from learn.rundir import RunDir
    from learn.sources import SourceSpec, evaluation_pieces, protocol_perturbations
    from octoolbox.tasks import make_task

    out = Path(out)
    trainings, experts, evaluations, files = [], [], [], []
    for task_name in tasks:
        if task_name not in PLANT_OF_TASK:
            raise ValueError(f"unknown task {task_name!r}; allowed: {', '.join(PLANT_OF_TASK)}")
        plant = PLANT_OF_TASK[task_name]
        perts, sweep = protocol_perturbations(make_task(plant, task_name))
        expert_file = out / "experts" / task_name / "evaluation.json"
        experts += evaluation_pieces(f"expert {task_name}", SourceSpec(
            "expert", plant=plant, task=task_name, seed=seed), expert_file, perts, trials,
            seed, sweep)
        files.append(expert_file)
        for policy in policies:
            run_dir = out / "runs" / f"{task_name}-{policy}"
            dtype = pinet_rollout_dtype if policy == "pinet" else None
            config = resolve(plant, task_name, policy, None, preset, seed=seed, device=device,
                             rollout_dtype=dtype, **(overrides or {}))
            train = f"train {task_name}-{policy}"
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
    pinet_rollout_dtype: str | None = None,
    jobs: int = 1,
    ray: str | None = None,
) -> Path:
    """Train, evaluate and report every (task, policy) pair; resumable piece by piece.

    ``pinet_rollout_dtype`` sets PI-Net's ``rollout_dtype`` (default float32). ``jobs``
    local worker processes (1: in this process) or, with ``ray`` (an address,
    :func:`learn.cluster.connect`), Ray tasks run the pieces; the results are the same.

    Layout: ``OUT/runs/TASK-POLICY/`` (an ``octool imitate`` run directory with its
    ``evaluation.json``), ``OUT/experts/TASK/evaluation.json``, ``OUT/report/report.md``.
    A finished run (:meth:`learn.rundir.RunDir.is_complete`), a finished
    cell and an existing evaluation file are not redone. Returns the report path.

    Raises
    ------
    learn.executor.PieceFailures
        After every other piece ran, if a piece failed (no report is written then).
    """
    from learn.executor import execute, make_backend
    from learn.report import load_evaluation, write_report

    pieces, files = reproduction_pieces(out, preset, tasks, policies, trials, seed, device,
                                        overrides, pinet_rollout_dtype)
    execute(pieces, make_backend(jobs, ray, log, progress), log)
    return write_report([load_evaluation(f) for f in files], Path(out) / "report")
