"""Turn ``evaluation.json`` files into the paper's Table 1 and sweep figures.

Each evaluation (``octool evaluate``) holds one policy (or the expert) on one
task: a cell per perturbation and optionally a sweep. :func:`collect` indexes
them by ``(task, perturbation, policy)``; :func:`table_markdown` lays them out
like Table 1 (rows task x perturbation, columns PI-Net .. Expert), each cell
"ours (paper)", and marks cells without an evaluation as *not run* rather
than inventing a number; :func:`plot_sweep` draws success rate against the
swept parameter, ours solid and the paper's dashed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from learn.paper import PERTURBATIONS, POLICIES, POLICY_TITLES, SWEEPS, TABLE1, TASK_TITLES


def load_evaluation(directory: str | os.PathLike) -> dict[str, Any]:
    """Read ``DIR/evaluation.json`` (or the file itself) with a clear error when absent."""
    path = Path(directory)
    if path.is_dir():
        path = path / "evaluation.json"
    if not path.exists():
        raise FileNotFoundError(
            f"{str(path)!r} does not exist: run `octool evaluate` on that directory first"
        )
    data = json.loads(path.read_text())
    for key in ("task", "source", "cells"):
        if key not in data:
            raise ValueError(f"{str(path)!r} is not an evaluation file: missing {key!r}")
    return data


def collect(evaluations: list[dict[str, Any]]) -> tuple[dict, dict]:
    """Index cells by ``(task, label, policy)`` and sweeps by ``(task, name, policy)``.

    A later evaluation of the same cell replaces an earlier one.
    """
    cells: dict[tuple[str, str, str], dict[str, Any]] = {}
    sweeps: dict[tuple[str, str, str], dict[str, Any]] = {}
    for ev in evaluations:
        policy = ev["source"].get("policy", "expert")
        for cell in ev["cells"]:
            cells[(ev["task"], cell["label"], policy)] = cell
        if "sweep" in ev:
            sw = ev["sweep"]
            sweeps[(ev["task"], sw["name"], policy)] = sw
    return cells, sweeps


def format_ours(cell: dict[str, Any] | None) -> str:
    """``"rate / mean±std"`` of one of our cells, or *not run*."""
    if cell is None:
        return "*not run*"
    rate = f"{cell['success_rate']:.1f}"
    if cell.get("cost_mean") is None:
        return f"{rate} / -"
    return f"{rate} / {cell['cost_mean']:.0f}±{cell['cost_std']:.0f}"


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
    for task, name in SWEEPS:
        if any((task, name, p) in sweeps for p in POLICIES):
            figure = plot_sweep(task, name, sweeps, out / f"sweep_{task}_{name}.png")
            parts += [f"![{task} {name} sweep]({figure.name})", ""]
    sources = sorted({(ev["task"], ev["source"].get("policy", "expert"),
                       ev["source"].get("run_dir", "")) for ev in evaluations})
    parts += ["## Sources", ""] + [f"- {t} / {p}: {d or 'expert'}" for t, p, d in sources]
    path = out / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path
