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
(``octool evaluate --K --U --planner-dtype --device``) are indexed as ``"pinet@K=...,U=..."``
(:func:`policy_key`):
they never replace Table 1's PI-Net cell either, and :func:`test_time_markdown` lays them
beside it.

Table 1's cells are marked (:data:`MARKS`, :func:`coverage_marks`) where the run's training
data cover the cell's perturbation, read from its ``config.json``. Beside the Table 1 runs
(in ``seeds/``, ``same-options/``, ``ablation/`` and ``variants/`` of the folder that holds
their folder: :func:`related_runs`) the report finds, by their ``config.json``: the extra
training seeds of a Table 1 run (mean and range in Table 1's cells, :func:`seed_groups`, and
each seed's rate drawn by :func:`plot_training_seeds`), the
reactive policies trained with an MPC-type recipe's options (:func:`same_options_markdown`)
and the runs whose training data do not cover a marked cell's perturbation
(:func:`counterparts_markdown`). Success rates are fractions in memory
(:func:`octoolbox.protocol.evaluation.read_evaluation` reads either file format) and percent in
print.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Any

from octoolbox.plotting import pyplot, save_figure
from octoolbox.protocol.evaluation import TEST_SEED, read_evaluation
from octoolbox.protocol.perturbations import OFFSET_AXES
from octoolbox_learn.experiments.paper import (
    PERTURBATIONS,
    POLICIES,
    POLICY_TITLES,
    SWEEPS,
    TABLE1,
    TASK_TITLES,
)
from octoolbox_learn.names import PLANNING_POLICIES, nest_planner
from octoolbox_learn.runfiles import RunFileError, read_json, read_jsonl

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
    try:
        data = read_evaluation(data, repr(str(path)))
    except ValueError as exc:
        raise RunFileError(str(exc)) from None
    data["loaded_from"] = str(path.parent)  # where the run (config.json, policy.pt) lives now
    return data


def run_directory(evaluation: dict[str, Any]) -> Path | None:
    """The trained run an evaluation belongs to, if its ``policy.pt`` is at hand."""
    for candidate in (evaluation.get("loaded_from"), evaluation["source"].get("run_dir")):
        if candidate and (Path(candidate) / "policy.pt").exists():
            return Path(candidate)
    return None


EXTENSION_SUFFIX = "+reference"


def run_config(evaluation: dict[str, Any]) -> dict[str, Any]:
    """The trained run's ``config.json``; ``{}`` for an expert or a run whose files are not
    at hand."""
    run = run_directory(evaluation)
    if run is None or not (run / "config.json").exists():
        return {}
    config = read_json(run / "config.json")
    if not isinstance(config, dict):
        raise RunFileError(f"{str(run / 'config.json')!r} is not a run configuration")
    return config


def run_policy_config(evaluation: dict[str, Any]) -> dict[str, Any]:
    """The ``policy`` section of the trained run's ``config.json`` (``{}``: see
    :func:`run_config`)."""
    return run_config(evaluation).get("policy", {})


TEST_TIME_MARK = "@"
SEED_MARK = "#seed="
# what `octool evaluate` records in an evaluation's source when a test setting is set for it
TEST_SETTINGS = ("K", "U", "rollout_dtype", "device")


def policy_key(evaluation: dict[str, Any]) -> str:
    """The evaluation's policy name (``"expert"`` for an expert), with
    :data:`EXTENSION_SUFFIX` when its run reads the previewed reference, and
    ``"@K=2000,U=2"`` when PI-Net ran at a test setting set for the evaluation (any of
    :data:`TEST_SETTINGS`: ``octool evaluate --K/--U/--planner-dtype/--device``; the suffix
    names the ``K`` and ``U`` it ran at, the run's own where unset)."""
    source = evaluation["source"]
    policy = source.get("policy", "expert")
    config = run_config(evaluation)
    if config.get("policy", {}).get("reference_preview", 0):
        policy += EXTENSION_SUFFIX
    if any(source.get(key) is not None for key in TEST_SETTINGS):
        K, U = pinet_setting(evaluation)
        policy += f"{TEST_TIME_MARK}K={K},U={U}"
    if config.get("seed", TEST_SEED) != 0:  # another training seed: never a Table 1 cell
        policy += f"{SEED_MARK}{config['seed']}"
    return policy


def policy_title(key: str) -> str:
    """``POLICY_TITLES`` of a :func:`policy_key` (``"MPC-RNN + reference"``,
    ``"PI-Net (K = 2000, U = 2)"``)."""
    key, _, seed = key.partition(SEED_MARK)
    key, _, setting = key.partition(TEST_TIME_MARK)
    base = key.removesuffix(EXTENSION_SUFFIX)
    title = POLICY_TITLES[base] + (" + reference" if base != key else "")
    title += f" ({setting.replace('=', ' = ').replace(',', ', ')})" if setting else ""
    return title + (f" (training seed {seed})" if seed else "")


def collect(evaluations: list[dict[str, Any]]) -> tuple[dict, dict]:
    """Index cells by ``(task, label, policy)`` and sweeps by ``(task, name, policy)``
    (``policy`` as :func:`policy_key` names it).

    A later evaluation of the same cell replaces an earlier one, except that a cell of
    fewer trials never replaces one of more. Each cell gets a ``"setting"`` note naming its
    evaluation's planner precision and device where they were set for it (``octool evaluate
    --planner-dtype/--device``).
    """
    cells: dict[tuple[str, str, str], dict[str, Any]] = {}
    sweeps: dict[tuple[str, str, str], dict[str, Any]] = {}
    for ev in map(read_evaluation, evaluations):
        policy = policy_key(ev)
        setting = ", ".join(ev["source"][k] for k in ("rollout_dtype", "device")
                            if ev["source"].get(k))
        config = run_config(ev)
        for cell in ev["cells"]:
            key = (ev["task"], cell["label"], policy)
            if key in cells and cells[key].get("trials", 0) > cell.get("trials", 0):
                continue
            cell = {**cell, "setting": setting} if setting else cell
            marks = coverage_marks(config, ev["task"], cell["label"]) if config else ""
            cells[key] = {**cell, "marks": marks} if marks else cell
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
        if policy_key(ev) in PLANNING_POLICIES:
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
    rate = f"{100 * cell['success_rate']:.1f}"
    if cell.get("cost_mean") is None:
        return f"{rate} / -"
    mean, std = cell["cost_mean"], cell["cost_std"]
    digits = 1 if abs(mean) < 10 else 0  # the expert's costs are often below 1
    return f"{rate} / {mean:.{digits}f}±{std:.{digits}f}"


def format_paper(value: tuple[float, float | None, float | None]) -> str:
    rate, mean, std = value
    rate_text = f"{rate:g}"
    return f"{rate_text} / -" if mean is None else f"{rate_text} / {mean:g}±{std:g}"


def table_markdown(cells: dict, seeds: dict | None = None) -> str:
    """Table 1 in Markdown: each cell is ours with its :data:`MARKS` and the paper's value
    in parentheses; where ``seeds`` (:func:`seed_groups`) has extra training seeds of the
    cell's run, their mean and range with seed 0's (:func:`format_seeds`)."""
    header = "| task | params | " + " | ".join(POLICY_TITLES[p] for p in POLICIES) + " |"
    lines = [header, "|" + "---|" * (len(POLICIES) + 2)]
    for task, perts in PERTURBATIONS.items():
        for i, pert in enumerate(perts):
            entries = []
            for policy in POLICIES:
                cell = cells.get((task, pert, policy))
                ours = format_ours(cell) + (cell.get("marks", "") if cell else "")
                entry = f"{ours} ({format_paper(TABLE1[(task, pert)][policy])})"
                rates = seed_rates(cells, seeds or {}, task, pert, policy)
                entries.append(entry + (f"; {format_seeds(rates)}" if len(rates) > 1 else ""))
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


# ============================================================================ training data
# The training-distribution options of config.json, with the value an older config.json
# that lacks the key ran with (the default of the field added later).
TRAINING_OPTIONS = {
    ("dagger", "collect_noise_std"): 0.0,
    ("dagger", "collect_x0_offset"): 0.0,
    ("dagger", "collect_x0_axes"): "xyz",
    ("expert", "reference_timing"): "clock",
    ("policy", "control_scaling"): "diagonal",
}
MPC_TYPE = ("pinet", "mpc-rnn", "mpc-fnn")
REACTIVE = ("fnn", "rnn")

MARK_INSIDE, MARK_PARTIAL, MARK_NOISE = "†", "‡", "§"
MARKS = {
    MARK_INSIDE: "the run's training episodes start offset in a ball (disc, segment) that "
                 "contains the test's offset sphere (`dagger.collect_x0_offset` at least its "
                 "radius, along all its axes): the test starts lie in the training data",
    MARK_PARTIAL: "the run's training episodes start offset along some of the test "
                  "offsets' directions or by less than their radius: the training data "
                  "cover part of the test starts",
    MARK_NOISE: "the run's training data were collected under control noise "
                "(`dagger.collect_noise_std` > 0) and the cell perturbs the controls with "
                "noise: the test noise overlaps the training noise",
}


def training_options(config: dict[str, Any]) -> dict[str, Any]:
    """``{"dagger.collect_noise_std": ..., ...}``: the run's :data:`TRAINING_OPTIONS`."""
    return {f"{section}.{key}": config.get(section, {}).get(key, default)
            for (section, key), default in TRAINING_OPTIONS.items()}


@functools.lru_cache(maxsize=64)
def _perturbation(task: str, label: str) -> Any:
    from octoolbox.protocol.perturbations import parse_perturbations
    from octoolbox.protocol.tasks import make_task
    from octoolbox_learn.names import PLANT_OF_TASK

    if task not in PLANT_OF_TASK:
        return None
    return parse_perturbations(label, make_task(PLANT_OF_TASK[task], task))[0]


def coverage_marks(config: dict[str, Any], task: str, label: str) -> str:
    """The :data:`MARKS` of the cell ``label`` of a run with ``config`` (its
    ``config.json``) on ``task``: its training data against the cell's perturbation."""
    pert = _perturbation(task, label)
    if pert is None:
        return ""
    opts = training_options(config)
    marks = ""
    offset, axes = float(opts["dagger.collect_x0_offset"]), opts["dagger.collect_x0_axes"]
    if pert.x0_offset > 0 and offset > 0:
        trained = set(OFFSET_AXES.get(axes, (0, 1, 2)))
        if trained >= set(pert.x0_axes) and offset >= pert.x0_offset:
            marks += MARK_INSIDE
        elif trained & set(pert.x0_axes):
            marks += MARK_PARTIAL
    noise = opts["dagger.collect_noise_std"]
    if any(float(v) > 0 for v in _as_list(pert.noise_std)) and any(
            float(v) > 0 for v in _as_list(noise)):
        marks += MARK_NOISE
    return marks


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def marks_legend(cells: dict) -> str | None:
    """The footnote of the marks Table 1's cells carry (None: none carries one)."""
    used = {m for (_, _, p), c in cells.items() if p in POLICIES for m in c.get("marks", "")}
    if not used:
        return None
    return "\n".join(f"- {m} {text}." for m, text in MARKS.items() if m in used)


def config_differences(config: dict[str, Any], reference: dict[str, Any],
                       ignore: tuple[str, ...] = ("seed", "device", "format")) -> list[str]:
    """``"section.key=value"`` for every key of ``config`` whose value differs from
    ``reference``'s, both read in today's format (:func:`current_config`): the
    :data:`TRAINING_OPTIONS` (with their defaults where a file lacks them), and the other keys
    both files have (a key only one has is a field added later, with the default the older
    file ran with)."""
    ours, theirs = _flat(current_config(config)), _flat(current_config(reference))
    ours.update(training_options(config))
    theirs.update(training_options(reference))
    return [f"{k}={_short(ours[k])}" for k in sorted(ours)
            if k in theirs and k.split(".")[0] not in ignore and ours[k] != theirs[k]]


RUN_CONFIG_KEYS = {"plant", "task", "preset", "seed", "device", "policy", "expert", "dagger",
                   "train"}


def current_config(config: dict[str, Any]) -> dict[str, Any]:
    """A ``config.json`` of any format in today's, every field filled in
    (:meth:`octoolbox_learn.dagger.RunConfig.from_dict`: a field an older file lacks gets the
    default
    that file ran with); a partial one (not a run's) gets the planner's fields nested only
    (:func:`octoolbox_learn.names.nest_planner`)."""
    if RUN_CONFIG_KEYS <= config.keys():
        from octoolbox_learn.dagger import RunConfig

        return RunConfig.from_dict(config).to_dict()
    return {**config, "policy": nest_planner(config.get("policy", {}))}


def _flat(config: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in config.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _short(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)


# ============================================================================ related runs
RELATED_FOLDERS = ("seeds", "same-options", "ablation", "variants")
EXPECTED_SEEDS = (0, 1, 2)  # the training seeds Table 1's mean and range are over
SEED_MARKERS = ("o", "^", "s")  # plot_training_seeds' marker of seed 0, 1, 2 (then again)


def related_runs(evaluations: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The trained runs (a folder with ``config.json`` and ``evaluation.json``) in
    :data:`RELATED_FOLDERS` of the folder above each given run's folder (``results/reproduction``
    for ``results/reproduction/runs/circle-fnn``), less the given runs; each loaded
    (:func:`load_evaluation`) with ``"config"`` (its ``config.json``) and ``"folder"`` (the
    related folder's name), sorted by path."""
    given, roots = set(), {}
    for ev in evaluations:
        run = run_directory(ev)
        if run is not None:
            given.add(run.resolve())
            roots.setdefault(run.resolve().parent.parent, run.parent.parent)  # as named
    found = []
    for root in (roots[r] for r in sorted(roots)):
        for folder in RELATED_FOLDERS:
            for run in sorted((root / folder).glob("*/config.json")):
                run = run.parent
                if run.resolve() in given or not (run / "evaluation.json").exists():
                    continue
                ev = load_evaluation(run)
                found.append({**ev, "config": read_json(run / "config.json"),
                              "folder": folder})
    return found


def seed_groups(evaluations: list[dict[str, Any]], related: list[dict[str, Any]]) -> dict:
    """``{(task, policy): {seed: evaluation}}``: the Table 1 run of each ``(task, policy)``
    as seed 0 (its ``config.json``'s seed must be 0) with the runs in ``seeds/`` of the same
    task and policy (``config.json``'s ``task``, ``policy.name`` and ``seed``).

    Raises :class:`RunFileError` naming the file for a run in ``seeds/`` without a Table 1
    run of its task and policy, with seed 0, a seed another run has, or an evaluation that
    is not of Table 1's test trials (``--seed 0``).
    """
    table1 = {}
    for ev in evaluations:
        if policy_key(ev) in POLICIES and run_config(ev):
            table1[(ev["task"], policy_key(ev))] = ev
    groups: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for ev in related:
        if ev["folder"] != "seeds":
            continue
        config, where = ev["config"], f"{ev['loaded_from']}/config.json"
        key = (config.get("task"), config.get("policy", {}).get("name"))
        seed = config.get("seed")
        if key not in table1:
            raise RunFileError(f"{where!r}: no Table 1 run of task {key[0]!r} and policy "
                               f"{key[1]!r} among the report's sources to be a seed of")
        if not isinstance(seed, int) or seed == 0:
            raise RunFileError(f"{where!r}: a training seed run needs \"seed\" other than 0 "
                               f"(Table 1's run is seed 0); got {seed!r}")
        if ev.get("seed", TEST_SEED) != TEST_SEED:
            raise RunFileError(f"{ev['loaded_from']!r}/evaluation.json is at --seed "
                               f"{ev.get('seed')}; Table 1's test trials are --seed {TEST_SEED}")
        group = groups.setdefault(key, {0: table1[key]})
        if seed in group:
            raise RunFileError(f"{where!r}: training seed {seed} of {key[0]} {key[1]} twice")
        group[seed] = ev
    return {k: dict(sorted(v.items())) for k, v in sorted(groups.items())}


def seed_rates(cells: dict, seeds: dict, task: str, label: str, policy: str) -> dict:
    """``{seed: success rate (fraction)}`` of one Table 1 cell over the training seeds of
    ``seeds`` (:func:`seed_groups`) that evaluated it; seed 0's is Table 1's cell."""
    group = seeds.get((task, policy))
    if not group or (task, label, policy) not in cells:
        return {}
    rates = {0: cells[(task, label, policy)]["success_rate"]}
    for seed, ev in group.items():
        cell = next((c for c in ev["cells"] if c["label"] == label), None)
        if seed and cell is not None:
            rates[seed] = cell["success_rate"]
    return rates


def format_seeds(rates: dict) -> str:
    """``"seeds 0-2: 99.5 [98.4-100.0]"``: mean and range [%] over the training seeds
    (named one by one, with "of 3" where fewer than :data:`EXPECTED_SEEDS` exist)."""
    values = [100 * r for r in rates.values()]
    names = sorted(rates)
    named = (f"{names[0]}-{names[-1]}" if names == list(range(names[0], names[-1] + 1))
             and len(names) > 2 else ",".join(map(str, names)))
    partial = "" if set(EXPECTED_SEEDS) <= set(names) else f" (of {len(EXPECTED_SEEDS)})"
    return (f"seeds {named}{partial}: {sum(values) / len(values):.1f} "
            f"[{min(values):.1f}-{max(values):.1f}]")


def seeds_line(seeds: dict) -> str | None:
    """Which training seeds each run has (None: no run has extra seeds)."""
    if not seeds:
        return None
    parts = []
    for (task, policy), group in seeds.items():
        missing = [s for s in EXPECTED_SEEDS if s not in group]
        note = f" (partial: no seed {', '.join(map(str, missing))})" if missing else ""
        parts.append(f"{TASK_TITLES.get(task, task)} {POLICY_TITLES.get(policy, policy)} "
                     f"{', '.join(map(str, group))}{note}")
    return ("Training seeds (Table 1's cell is seed 0; the mean and range [min-max] of the "
            "success rate [%] over the seeds follow it): " + "; ".join(parts) + ".")


def seed_differences(seeds: dict) -> list[str]:
    """One line per extra seed whose ``config.json`` differs from seed 0's in more than the
    seed (:func:`config_differences`)."""
    lines = []
    for (task, policy), group in seeds.items():
        reference = run_config(group[0])
        for seed, ev in group.items():
            if seed and (diff := config_differences(ev["config"], reference)):
                lines.append(f"{TASK_TITLES.get(task, task)} {POLICY_TITLES.get(policy, policy)}"
                             f" seed {seed} differs from seed 0 in: " + ", ".join(diff))
    return lines


def at_or_above_markdown(cells: dict, seeds: dict) -> str:
    """Per policy, the rows where our success rate is at or above the paper's: seed 0's
    (Table 1) and the training-seed mean's (seed 0's where a run has no extra seeds); and
    the best MPC-type policy against the paper's best MPC-type policy."""
    rows = [(task, pert) for task, perts in PERTURBATIONS.items() for pert in perts]

    def ours(task: str, pert: str, policy: str, mean: bool) -> float | None:
        rates = seed_rates(cells, seeds, task, pert, policy) if mean else {}
        if rates:
            return 100 * sum(rates.values()) / len(rates)
        cell = cells.get((task, pert, policy))
        return None if cell is None else 100 * cell["success_rate"]

    def count(policies: tuple[str, ...], mean: bool) -> str:
        hits = run = 0
        for task, pert in rows:
            values = [ours(task, pert, p, mean) for p in policies]
            if any(v is None for v in values):
                continue
            run += 1
            paper = max(TABLE1[(task, pert)][p][0] for p in policies)
            hits += max(values) >= paper - 1e-9
        return f"{hits} of {run}"

    lines = ["| policy | rows at or above the paper (seed 0) | (training-seed mean) | "
             "rows with extra seeds |", "|---|---|---|---|"]
    groups = [((p,), POLICY_TITLES[p]) for p in POLICIES if p != "expert"]
    groups.append((MPC_TYPE, "best MPC-type (against the paper's best MPC-type)"))
    for policies, title in groups:
        extra = sum(len(seed_rates(cells, seeds, t, r, p)) > 1
                    for t, r in rows for p in policies)
        lines.append(f"| {title} | {count(policies, False)} | {count(policies, True)} | "
                     f"{extra} |")
    return "\n".join(lines)


def same_options_markdown(cells: dict, related: list[dict[str, Any]],
                          evaluations: list[dict[str, Any]]) -> str | None:
    """The reactive policies trained with an MPC-type recipe's options (the runs in
    ``same-options/``, by their ``config.json``) beside the Table 1 policies, one row per
    task and perturbation; a line per run names its training options and the Table 1
    MPC-type runs that share them. None without such runs."""
    runs = {}
    for ev in related:
        policy = ev["config"].get("policy", {}).get("name")
        if ev["folder"] == "same-options":
            if policy not in REACTIVE:
                raise RunFileError(f"{ev['loaded_from']!r}/config.json: same-options/ holds "
                                   f"reactive policies ({', '.join(REACTIVE)}); got {policy!r}")
            runs[(ev["task"], policy)] = ev
    if not runs:
        return None
    same = {(task, cell["label"], policy): cell for (task, policy), ev in runs.items()
            for cell in ev["cells"]}
    table1 = {(ev["task"], policy_key(ev)): run_config(ev) for ev in evaluations
              if policy_key(ev) in MPC_TYPE and run_config(ev)}
    columns = [(p, f"{POLICY_TITLES[p]} (MPC-type options)") for p in REACTIVE] + [
        (p, POLICY_TITLES[p]) for p in REACTIVE + MPC_TYPE]
    lines = ["| task | params | " + " | ".join(t for _, t in columns) + " |",
             "|" + "---|" * (len(columns) + 2)]
    for task, perts in PERTURBATIONS.items():
        if not any(t == task for t, _ in runs):
            continue
        for i, pert in enumerate(perts):
            entries = [format_ours(same.get((task, pert, p))) for p in REACTIVE]
            entries += [format_ours(cells.get((task, pert, p))) for p in REACTIVE + MPC_TYPE]
            title = TASK_TITLES[task] if i == 0 else ""
            lines.append(f"| {title} | {pert} | " + " | ".join(entries) + " |")
    notes = []
    for (task, policy), ev in sorted(runs.items()):
        opts = training_options(ev["config"])
        shared = [POLICY_TITLES[p] for p in MPC_TYPE
                  if (task, p) in table1 and training_options(table1[(task, p)]) == opts]
        notes.append(f"- {TASK_TITLES.get(task, task)} {POLICY_TITLES[policy]} "
                     f"(`{ev['loaded_from']}`): "
                     + ", ".join(f"{k.split('.')[1]} {_short(v)}" for k, v in opts.items())
                     + (f"; the training options of {', '.join(shared)}" if shared else
                        "; the training options of no Table 1 MPC-type run"))
    return "\n".join(lines) + "\n\n" + "\n".join(notes)


def counterparts_markdown(cells: dict, related: list[dict[str, Any]],
                          evaluations: list[dict[str, Any]]) -> str | None:
    """For each marked Table 1 cell, the committed runs of the same task and policy (seed 0,
    the state alone) whose training data do not cover its perturbation, in ``ablation/`` and
    ``variants/``: their cell and how their ``config.json`` differs from the Table 1 run's.
    None without such runs."""
    table1 = {(ev["task"], policy_key(ev)): run_config(ev) for ev in evaluations
              if policy_key(ev) in POLICIES and run_config(ev)}
    rows = []
    for task, perts in PERTURBATIONS.items():
        for pert in perts:
            for policy in POLICIES:
                cell = cells.get((task, pert, policy))
                if not cell or not cell.get("marks"):
                    continue
                for ev in related:
                    config = ev["config"]
                    if (ev["folder"] not in ("ablation", "variants") or ev["task"] != task
                            or config.get("policy", {}).get("name") != policy
                            or config.get("seed", 0) != 0
                            or config.get("policy", {}).get("reference_preview", 0)
                            or coverage_marks(config, task, pert)):
                        continue
                    other = next((c for c in ev["cells"] if c["label"] == pert), None)
                    if other is None:
                        continue
                    diff = config_differences(config, table1[(task, policy)])
                    rows.append(f"| {TASK_TITLES[task]} | {pert} | {POLICY_TITLES[policy]} | "
                                f"{format_ours(cell)}{cell['marks']} | {format_ours(other)} | "
                                f"`{ev['loaded_from']}` | {', '.join(diff) or '-'} |")
    if not rows:
        return None
    return "\n".join(["| task | params | policy | Table 1 | uncovered run | run | "
                      "its config.json differs from Table 1's run in |",
                      "|---|---|---|---|---|---|---|"] + rows)


def _save(fig: Any, path: str | os.PathLike) -> Path:
    """:func:`octoolbox.plotting.save_figure`, then close the figure; the path."""
    save_figure(fig, path)
    pyplot().close(fig)
    return Path(path)


def plot_training_seeds(cells: dict, seeds: dict, path: str | os.PathLike) -> Path:
    """The success rate of each training seed in every cell of the runs with extra seeds
    (:func:`seed_groups`): one panel per task and policy, a marker per seed, the paper's
    value as a black bar, the seeds' mean as a grey one."""
    plt = pyplot()
    tasks = [t for t in TASK_TITLES if any(k[0] == t for k in seeds)]
    policies = [p for p in POLICIES if any(k[1] == p for k in seeds)]
    fig, axes = plt.subplots(len(tasks), len(policies), squeeze=False, sharey=True,
                             figsize=(3.6 * len(policies), 3.0 * len(tasks)))
    for ax_row, task in zip(axes, tasks, strict=True):
        labels = PERTURBATIONS[task]
        for ax, policy in zip(ax_row, policies, strict=True):
            ax.set_title(f"{TASK_TITLES[task]}: {POLICY_TITLES[policy]}", fontsize="medium")
            ax.set_xticks(range(len(labels)), labels, fontsize="small")
            ax.set_ylim(-3, 103)
            ax.grid(alpha=0.3)
            for x, label in enumerate(labels):
                rates = seed_rates(cells, seeds, task, label, policy)
                for seed, rate in rates.items():
                    marker = SEED_MARKERS[seed % len(SEED_MARKERS)]
                    ax.plot(x + 0.12 * (seed - 1), 100 * rate, marker, color=f"C{seed}", ms=5,
                            label=f"seed {seed}" if x == 0 else None)
                if rates:
                    mean = 100 * sum(rates.values()) / len(rates)
                    ax.plot([x - 0.3, x + 0.3], [mean, mean], color="0.5", lw=2)
                ax.plot([x - 0.3, x + 0.3], [TABLE1[(task, label)][policy][0]] * 2, "k-", lw=1)
    for ax in axes[:, 0]:
        ax.set_ylabel("success rate [%]")
    axes[0, 0].legend(fontsize="small", loc="lower left")
    fig.suptitle("Training seeds at the 128 test trials (black: the paper, grey: the mean)")
    fig.tight_layout()
    return _save(fig, path)


def plot_sweep(task: str, name: str, sweeps: dict, path: str | os.PathLike) -> Path:
    """Success rate against ``name``: ours (solid, where evaluated) and the paper's (dashed)."""
    plt = pyplot()
    paper = SWEEPS[(task, name)]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, policy in enumerate(p for p in POLICIES if p != "expert" or (task, name, p) in sweeps):
        color = f"C{i}"
        if policy in paper:
            ax.plot(paper["values"], paper[policy], "--", color=color, alpha=0.6)
        ours = sweeps.get((task, name, policy))
        if ours is not None:
            rates = [100 * c["success_rate"] for c in ours["cells"]]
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
    return _save(fig, path)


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
    import numpy as np

    from octoolbox.protocol.evaluation import run_trials, score
    from octoolbox.protocol.perturbations import parse_perturbations
    from octoolbox_learn.experiments.sources import run_source

    plt = pyplot()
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
    return _save(fig, path)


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


def _markdown_tables(lines: list[str]) -> list[tuple[int, int]]:
    """``(start, stop)`` line ranges of the markdown tables of ``lines`` (a ``|`` header row
    followed by a ``|---`` rule and its ``|`` rows)."""
    out, i = [], 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def quote_tables(page: str, report: str) -> tuple[str, int]:
    """``page`` with each table whose header row is a header row of a table of ``report``
    replaced by the report's table (the first with that header); and how many changed.
    Tables of ``page`` with a header the report does not have are left alone, so a prose
    page quotes the generated tables and keeps its own."""
    page_lines, report_lines = page.split("\n"), report.split("\n")
    by_header: dict[str, list[str]] = {}
    for a, b in _markdown_tables(report_lines):
        by_header.setdefault(report_lines[a], report_lines[a:b])
    changed = 0
    for a, b in reversed(_markdown_tables(page_lines)):
        new = by_header.get(page_lines[a])
        if new is not None and page_lines[a:b] != new:
            page_lines[a:b] = new
            changed += 1
    return "\n".join(page_lines), changed


def write_report(evaluations: list[dict[str, Any]], out: str | os.PathLike) -> Path:
    """Write ``OUT/report.md`` and the sweep figures; returns the report path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    evaluations = [read_evaluation(ev) for ev in evaluations]
    cells, sweeps = collect(evaluations)
    related = related_runs(evaluations)
    seeds = seed_groups(evaluations, related)
    parts = [
        "# Reproduction of Table 1",
        "",
        "Each cell: our success rate [%] / cost mean±std over successful trials, with the "
        "paper's value in parentheses. *not run* marks cells we have not evaluated.",
        "",
        table_markdown(cells, seeds),
        "",
    ]
    if legend := marks_legend(cells):
        parts += [legend, ""]
    if line := seeds_line(seeds):
        parts += [line, ""] + [f"- {d}" for d in seed_differences(seeds)]
        parts += [""] if seed_differences(seeds) else []
        figure = plot_training_seeds(cells, seeds, out / "training_seeds.png")
        parts += [f"![training seeds]({figure.name})", ""]
    if line := pinet_settings_line(evaluations):
        parts += [line, ""]
    if cells:
        parts += ["## Rows at or above the paper", "",
                  "Rows of Table 1 where our success rate is at or above the paper's, of the "
                  "rows evaluated: seed 0 (Table 1's cells) and the mean over the training "
                  "seeds (seed 0's cell where a run has no extra seeds).", "",
                  at_or_above_markdown(cells, seeds), ""]
    if same := same_options_markdown(cells, related, evaluations):
        parts += ["## The same training distribution", "",
                  "Reactive policies trained with an MPC-type recipe's options (runs in "
                  "`same-options/`) beside Table 1's; each cell: success rate [%] / cost "
                  "mean±std over the successful trials.", "", same, ""]
    if counterparts := counterparts_markdown(cells, related, evaluations):
        parts += ["## Marked cells beside runs whose training data do not cover them", "",
                  "For each marked cell of Table 1, the committed runs of the same task and "
                  "policy (in `ablation/` and `variants/`) whose training data do not cover "
                  "its perturbation; they differ from the Table 1 run in more than that "
                  "(the last column).", "", counterparts, ""]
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
    used = [ev for ev in related if f"`{ev['loaded_from']}`" in "\n".join(parts)
            or ev["folder"] == "seeds"]
    if used:
        parts += ["", "Found beside them (by their `config.json`) and laid out above:", ""] + [
            f"- {ev['task']} / {ev['config'].get('policy', {}).get('name')} "
            f"(training seed {ev['config'].get('seed')}): {ev['loaded_from']}" for ev in used]
    path = out / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path
