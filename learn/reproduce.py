"""Drive the whole Table 1 reproduction, resumably.

:func:`reproduce` trains every (task, policy) pair of the paper with ``learn.dagger.run``
(resuming unfinished runs), evaluates each and the experts (:mod:`learn.sources`), and writes
the report (:mod:`learn.report`); every finished piece is skipped when it is called again, so
the fifteen trainings can span several sittings.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from learn.names import PLANT_OF_TASK, POLICY_NAMES
from learn.sources import expert_source, run_source, write_protocol_evaluation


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
) -> Path:
    """Train, evaluate and report every (task, policy) pair; resumable piece by piece.

    ``pinet_rollout_dtype`` sets PI-Net's ``rollout_dtype`` (default float32).

    Layout: ``OUT/runs/TASK-POLICY/`` (an ``octool imitate`` run directory with its
    ``evaluation.json``), ``OUT/experts/TASK/evaluation.json``, ``OUT/report/report.md``.
    A run whose ``policy.pt`` and all iterations exist and an evaluation file that
    exists are not redone. Returns the report path.
    """
    from learn.dagger import run
    from learn.presets import resolve
    from learn.report import load_evaluation, write_report

    out = Path(out)
    evaluations = []
    for task_name in tasks:
        if task_name not in PLANT_OF_TASK:
            raise ValueError(f"unknown task {task_name!r}; allowed: {', '.join(PLANT_OF_TASK)}")
        plant = PLANT_OF_TASK[task_name]
        expert_file = out / "experts" / task_name / "evaluation.json"
        if not expert_file.exists():
            log(f"evaluating the {task_name} expert")
            task, make, source = expert_source(plant, task_name, seed=seed)
            write_protocol_evaluation(expert_file, task, make, source, trials, seed, log)
        evaluations.append(load_evaluation(expert_file))
        for policy in policies:
            run_dir = out / "runs" / f"{task_name}-{policy}"
            dtype = pinet_rollout_dtype if policy == "pinet" else None
            config = resolve(plant, task_name, policy, None, preset, seed=seed, device=device,
                             rollout_dtype=dtype, **(overrides or {}))
            log(f"training {task_name} / {policy} ({preset}) in {run_dir}")
            resume = (run_dir / "config.json").exists()
            run(config, run_dir, resume=resume, progress=progress, log=log)
            eval_file = run_dir / "evaluation.json"
            if not eval_file.exists():
                log(f"evaluating {task_name} / {policy}")
                task, make, source = run_source(run_dir)
                write_protocol_evaluation(eval_file, task, make, source, trials, seed, log)
            evaluations.append(load_evaluation(eval_file))
    return write_report(evaluations, out / "report")
