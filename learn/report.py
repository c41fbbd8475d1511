"""The reproduction report: Table 1, the sweep figures, Figure 6 and wall times from evaluations.

Each evaluation (``octool evaluate``) holds one policy (or the expert) on one
task: a cell per perturbation and optionally a sweep. :func:`collect` indexes
them by ``(task, perturbation, policy)``; :func:`table_markdown` lays them out
like Table 1 (rows task x perturbation, columns PI-Net .. Expert), each cell
"ours (paper)", and marks cells without an evaluation as *not run* rather
than inventing a number; :func:`plot_sweep` draws success rate against the
swept parameter, ours solid and the paper's dashed; :func:`plot_offset_paths`
flies trained figure-of-8 policies from offset initial positions (the paper's
Figure 6). Runs whose policies read the previewed reference (an extension,
``PolicyConfig.reference_preview > 0``) are indexed as ``"POLICY+reference"``: they never
replace a Table 1 cell and are laid out in a table of their own
(:func:`extension_markdown`). PI-Net evaluations run at a test-time ``K``/``U`` of their own
(``octool evaluate --K --U --rollout-dtype --device``) are indexed as ``"pinet@K=...,U=..."``
(:func:`policy_key`):
they never replace Table 1's PI-Net cell either, and :func:`test_time_markdown` lays them
beside it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from learn.paper import PERTURBATIONS, POLICIES, POLICY_TITLES, SWEEPS, TABLE1, TASK_TITLES
from learn.runfiles import RunFileError, read_json, read_jsonl

# The paper's Figure 6: figure-of-8 paths from offset initial positions, reactive vs MPC-type.
OFFSET_FIGURE_POLICIES = ("fnn", "mpc-rnn")
OFFSET_FIGURE_TRIALS = 8


def load_evaluation(directory: str | os.PathLike) -> dict[str, Any]:
    """Read ``DIR/evaluation.json`` (or the file itself) with a clear error when absent."""
    path = Path(directory)
    if path.is_dir():
        path = path / "evaluation.json"
    if not path.exists():
        raise FileNotFoundError(
            f"{str(path)!r} does not exist: run `octool evaluate` on that directory first"
        )
    data = read_json(path)
    for key in ("task", "source", "cells"):
        if not isinstance(data, dict) or key not in data:
            raise RunFileError(f"{str(path)!r} is not an evaluation file: missing {key!r}")
    data["loaded_from"] = str(path.parent)  # where the run (config.json, policy.pt) lives now
    return data


def run_directory(evaluation: dict[str, Any]) -> Path | None:
    """The trained run an evaluation belongs to, if its ``policy.pt`` is at hand."""
    for candidate in (evaluation.get("loaded_from"), evaluation["source"].get("run_dir")):
        if candidate and (Path(candidate) / "policy.pt").exists():
            return Path(candidate)
    return None


EXTENSION_SUFFIX = "+reference"


def run_policy_config(evaluation: dict[str, Any]) -> dict[str, Any]:
    """The ``policy`` section of the trained run's ``config.json``; ``{}`` for an expert or
    a run whose files are not at hand."""
    run = run_directory(evaluation)
    if run is None or not (run / "config.json").exists():
        return {}
    return read_json(run / "config.json").get("policy", {})


TEST_TIME_MARK = "@"
# what `octool evaluate` records in an evaluation's source when a test setting is set for it
TEST_SETTINGS = ("K", "U", "rollout_dtype", "device")


def policy_key(evaluation: dict[str, Any]) -> str:
    """The evaluation's policy name (``"expert"`` for an expert), with
    :data:`EXTENSION_SUFFIX` when its run reads the previewed reference, and
    ``"@K=2000,U=2"`` when PI-Net ran at a test setting set for the evaluation (any of
    :data:`TEST_SETTINGS`: ``octool evaluate --K/--U/--rollout-dtype/--device``; the suffix
    names the ``K`` and ``U`` it ran at, the run's own where unset)."""
    source = evaluation["source"]
    policy = source.get("policy", "expert")
    if run_policy_config(evaluation).get("reference_preview", 0):
        policy += EXTENSION_SUFFIX
    if any(source.get(key) is not None for key in TEST_SETTINGS):
        K, U = pinet_setting(evaluation)
        policy += f"{TEST_TIME_MARK}K={K},U={U}"
    return policy


def policy_title(key: str) -> str:
    """``POLICY_TITLES`` of a :func:`policy_key` (``"MPC-RNN + reference"``,
    ``"PI-Net (K = 2000, U = 2)"``)."""
    key, _, setting = key.partition(TEST_TIME_MARK)
    base = key.removesuffix(EXTENSION_SUFFIX)
    title = POLICY_TITLES[base] + (" + reference" if base != key else "")
    return title + (f" ({setting.replace('=', ' = ').replace(',', ', ')})" if setting else "")


def collect(evaluations: list[dict[str, Any]]) -> tuple[dict, dict]:
    """Index cells by ``(task, label, policy)`` and sweeps by ``(task, name, policy)``
    (``policy`` as :func:`policy_key` names it).

    A later evaluation of the same cell replaces an earlier one, except that a cell of
    fewer trials never replaces one of more. Each cell gets a ``"setting"`` note naming its
    evaluation's planner precision and device where they were set for it (``octool evaluate
    --rollout-dtype/--device``).
    """
    cells: dict[tuple[str, str, str], dict[str, Any]] = {}
    sweeps: dict[tuple[str, str, str], dict[str, Any]] = {}
    for ev in evaluations:
        policy = policy_key(ev)
        setting = ", ".join(ev["source"][k] for k in ("rollout_dtype", "device")
                            if ev["source"].get(k))
        for cell in ev["cells"]:
            key = (ev["task"], cell["label"], policy)
            if key in cells and cells[key].get("trials", 0) > cell.get("trials", 0):
                continue
            cells[key] = {**cell, "setting": setting} if setting else cell
        if "sweep" in ev:
            sw = ev["sweep"]
            sweeps[(ev["task"], sw["name"], policy)] = sw
    return cells, sweeps


def pinet_setting(evaluation: dict[str, Any]) -> tuple[Any, Any]:
    """PI-Net's test-time ``(K, U)`` of an evaluation: the ones it was run with, else the
    trained run's own (its ``config.json``), else ``None``."""
    source = evaluation["source"]
    K, U = source.get("K"), source.get("U")
    if K is None or U is None:
        policy = run_policy_config(evaluation)
        K = K if K is not None else policy.get("samples")
        U = U if U is not None else policy.get("iterations")
    return K, U


def pinet_settings_line(evaluations: list[dict[str, Any]]) -> str | None:
    """One sentence naming PI-Net's test-time ``K`` and ``U`` per task (None: no PI-Net)."""
    settings = {}
    for ev in evaluations:  # a later evaluation replaces an earlier one, as in collect
        if policy_key(ev) == "pinet":
            settings[ev["task"]] = pinet_setting(ev)
    if not settings:
        return None
    tasks = [t for t in TASK_TITLES if t in settings] + sorted(set(settings) - set(TASK_TITLES))
    parts = [f"{TASK_TITLES.get(t, t)} K = {settings[t][0]}, U = {settings[t][1]}"
             for t in tasks]
    return ("PI-Net's test-time setting (the paper's: K = 2000 to 6000, U = 2): "
            + "; ".join(parts) + ".")


def format_ours(cell: dict[str, Any] | None) -> str:
    """``"rate / mean±std"`` of one of our cells, or *not run*."""
    if cell is None:
        return "*not run*"
    rate = f"{cell['success_rate']:.1f}"
    if cell.get("cost_mean") is None:
        return f"{rate} / -"
    mean, std = cell["cost_mean"], cell["cost_std"]
    digits = 1 if abs(mean) < 10 else 0  # the expert's costs are often below 1
    return f"{rate} / {mean:.{digits}f}±{std:.{digits}f}"


def format_paper(value: tuple[float, float | None, float | None]) -> str:
    rate, mean, std = value
    rate_text = f"{rate:g}"
    return f"{rate_text} / -" if mean is None else f"{rate_text} / {mean:g}±{std:g}"


def table_markdown(cells: dict) -> str:
    """Table 1 in Markdown: each cell is ours with the paper's value in parentheses."""
    header = "| task | params | " + " | ".join(POLICY_TITLES[p] for p in POLICIES) + " |"
    lines = [header, "|" + "---|" * (len(POLICIES) + 2)]
    for task, perts in PERTURBATIONS.items():
        for i, pert in enumerate(perts):
            entries = []
            for policy in POLICIES:
                ours = format_ours(cells.get((task, pert, policy)))
                entries.append(f"{ours} ({format_paper(TABLE1[(task, pert)][policy])})")
            title = TASK_TITLES[task] if i == 0 else ""
            lines.append(f"| {title} | {pert} | " + " | ".join(entries) + " |")
    return "\n".join(lines)


def extension_markdown(cells: dict) -> str | None:
    """The runs that read the reference, by task and perturbation: each cell ours with the
    same policy's Table 1 cell (the state alone) in parentheses; None without such runs."""
    keys = sorted({policy for (_, _, policy) in cells if policy.endswith(EXTENSION_SUFFIX)},
                  key=lambda k: POLICIES.index(k.removesuffix(EXTENSION_SUFFIX)))
    if not keys:
        return None
    lines = ["| task | params | " + " | ".join(policy_title(k) for k in keys) + " |",
             "|" + "---|" * (len(keys) + 2)]
    for task, perts in PERTURBATIONS.items():
        if not any((task, pert, k) in cells for pert in perts for k in keys):
            continue
        for i, pert in enumerate(perts):
            entries = [f"{format_ours(cells.get((task, pert, k)))} (state only: "
                       f"{format_ours(cells.get((task, pert, k.removesuffix(EXTENSION_SUFFIX))))})"
                       for k in keys]
            title = TASK_TITLES[task] if i == 0 else ""
            lines.append(f"| {title} | {pert} | " + " | ".join(entries) + " |")
    return "\n".join(lines)


def plot_sweep(task: str, name: str, sweeps: dict, path: str | os.PathLike) -> Path:
    """Success rate against ``name``: ours (solid, where evaluated) and the paper's (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paper = SWEEPS[(task, name)]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, policy in enumerate(p for p in POLICIES if p != "expert" or (task, name, p) in sweeps):
        color = f"C{i}"
        if policy in paper:
            ax.plot(paper["values"], paper[policy], "--", color=color, alpha=0.6)
        ours = sweeps.get((task, name, policy))
        if ours is not None:
            rates = [c["success_rate"] for c in ours["cells"]]
            ax.plot(ours["values"], rates, "-o", color=color, ms=3, label=POLICY_TITLES[policy])
        elif policy in paper:
            ax.plot([], [], "--", color=color, label=f"{POLICY_TITLES[policy]} (paper only)")
    unit = {"mass": "kg", "pole_length": "m"}.get(name, "")
    ax.set_xlabel(f"{name} [{unit}]" if unit else name)
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(-3, 103)
    ax.set_title(f"{TASK_TITLES[task]}: success vs {name} (ours solid, paper dashed)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_offset_paths(
    run_dirs: dict[str, Path],
    path: str | os.PathLike,
    trials: int = OFFSET_FIGURE_TRIALS,
    seed: int = 0,
) -> Path:
    """Figure 6: top views of figure-of-8 flights from ``x0+0.5`` initial offsets.

    ``run_dirs`` maps panel names (policy names, or any label) to trained
    quadcopter run directories, usually figure-of-8; one panel each with
    ``trials`` seeded trials (the same initial states in every panel), the
    target curve dashed, failed trials (cost above the
    threshold or diverged) in red.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from learn.sources import run_source
    from octoolbox.evaluation import run_trials, score
    from octoolbox.perturbations import parse_perturbations

    fig, axes = plt.subplots(1, len(run_dirs), figsize=(4.4 * len(run_dirs), 4), squeeze=False)
    task_titles = set()
    for ax, (policy, run_dir) in zip(axes[0], run_dirs.items(), strict=True):
        task, make, _ = run_source(run_dir)
        offset = parse_perturbations("x0+0.5", task)[0]
        batch = run_trials(task, make(trials), offset, trials=trials, seed=seed)
        cell = score(task, batch, offset.label)
        task_titles.add(TASK_TITLES.get(task.name, task.name))
        ref = task.curve.points(512)
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1)
        for i, cost in enumerate(cell.costs):
            xy = batch.states[i, :, :2]
            xy = xy[np.all(np.isfinite(xy), axis=1) & np.all(np.abs(xy) < 5, axis=1)]
            ok = cost <= task.failure_threshold
            ax.plot(xy[:, 0], xy[:, 1], lw=0.9, color="C0" if ok else "C3", alpha=0.8)
            ax.plot(*xy[0], "o", ms=3, color="C0" if ok else "C3")
        ax.set_title(f"{POLICY_TITLES.get(policy, policy)}: {cell.success_percent:.0f} % of "
                     f"{trials} succeed", fontsize="medium")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_xlim(-2, 2)
        ax.set_ylim(-2, 2)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{', '.join(sorted(task_titles))}: starts offset by 0.5 m (failures red)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def test_time_markdown(cells: dict) -> str | None:
    """PI-Net at test-time settings of its own (:func:`policy_key`'s ``@K=..,U=..``) beside
    its Table 1 cell and the paper's, one row per task and perturbation that has such a
    cell; each with its trials and, where set for it, the planner's precision and device.
    None when there are none."""
    keys = sorted({p for (_, _, p) in cells if p.startswith("pinet" + TEST_TIME_MARK)})
    if not keys:
        return None
    header = "| task | params | PI-Net (Table 1) | " + " | ".join(
        f"{policy_title(k)} | trials" for k in keys) + " | paper PI-Net |"
    lines = [header, "|" + "---|" * (3 + 2 * len(keys) + 1)]
    for task, perts in PERTURBATIONS.items():
        rows = [pert for pert in perts if any((task, pert, k) in cells for k in keys)]
        for i, pert in enumerate(rows):
            entries = [format_ours(cells.get((task, pert, "pinet")))]
            for k in keys:
                cell = cells.get((task, pert, k))
                trials = "-" if cell is None else ", ".join(
                    filter(None, (str(cell.get("trials", "?")), cell.get("setting"))))
                entries += [format_ours(cell), trials]
            entries.append(format_paper(TABLE1[(task, pert)]["pinet"]))
            title = TASK_TITLES[task] if i == 0 else ""
            lines.append(f"| {title} | {pert} | " + " | ".join(entries) + " |")
    return "\n".join(lines)


def wall_times_markdown(evaluations: list[dict[str, Any]]) -> str:
    """Training and evaluation wall times per source (``metrics.jsonl``, ``evaluation.json``)."""
    lines = ["| task | policy | iterations | training [min] | evaluation [min] |",
             "|---|---|---|---|---|"]
    for ev in sorted(evaluations, key=lambda e: (e["task"], policy_key(e))):
        policy = policy_key(ev)
        run_dir = run_directory(ev)
        iterations, training = "-", "-"
        if run_dir is not None and (run_dir / "metrics.jsonl").exists():
            rows = read_jsonl(run_dir / "metrics.jsonl")
            iterations = str(len(rows))
            training = f"{sum(r['seconds'] for r in rows) / 60:.1f}"
        evaluation = f"{ev['seconds'] / 60:.1f}" if "seconds" in ev else "-"
        lines.append(f"| {TASK_TITLES.get(ev['task'], ev['task'])} | {policy_title(policy)} | "
                     f"{iterations} | {training} | {evaluation} |")
    return "\n".join(lines)


def write_report(evaluations: list[dict[str, Any]], out: str | os.PathLike) -> Path:
    """Write ``OUT/report.md`` and the sweep figures; returns the report path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cells, sweeps = collect(evaluations)
    parts = [
        "# Reproduction of Table 1",
        "",
        "Each cell: our success rate [%] / cost mean±std over successful trials, with the "
        "paper's value in parentheses. *not run* marks cells we have not evaluated.",
        "",
        table_markdown(cells),
        "",
    ]
    if line := pinet_settings_line(evaluations):
        parts += [line, ""]
    if test_time := test_time_markdown(cells):
        parts += ["## PI-Net at test-time settings of its own", "",
                  "Each cell: success rate [%] / cost mean±std over the successful trials; "
                  "*not run* where that cell was not evaluated at that setting; the trials "
                  "column names the planner's precision where it was set for the evaluation "
                  "(else the run's own).", "",
                  test_time, ""]
    if extension := extension_markdown(cells):
        parts += ["## Extension: the previewed reference in the policies' inputs", "",
                  "Not the protocol (its policies read the state alone): runs trained with "
                  "`--reference-preview`, each cell with the same policy's Table 1 cell.", "",
                  extension, ""]
    for task, name in SWEEPS:
        if any((task, name, p) in sweeps for p in POLICIES):
            figure = plot_sweep(task, name, sweeps, out / f"sweep_{task}_{name}.png")
            parts += [f"![{task} {name} sweep]({figure.name})", ""]
    fig8_runs = {policy_key(ev): run_directory(ev) for ev in evaluations
                 if ev["task"] == "fig8"}
    offset_runs = {p: fig8_runs[p] for p in OFFSET_FIGURE_POLICIES if fig8_runs.get(p)}
    if offset_runs:
        figure = plot_offset_paths(offset_runs, out / "paths_fig8_x0.png")
        parts += [f"![figure-of-8 from offset initial positions]({figure.name})", ""]
    sources = sorted({(ev["task"], policy_key(ev),
                       ev.get("loaded_from") or ev["source"].get("run_dir", ""))
                      for ev in evaluations})
    parts += ["## Wall times", "", wall_times_markdown(evaluations), ""]
    parts += ["## Sources", ""] + [f"- {t} / {p}: {d or 'expert'}" for t, p, d in sources]
    path = out / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path
