"""Hyperparameter search over a run configuration with Ray Tune (``octool tune``).

A search space names fields of :class:`octoolbox_learn.dagger.RunConfig` by section and field,
``SECTION.FIELD=DISTRIBUTION:ARGS`` (:func:`parse_space`):

- sections: ``policy`` (:class:`octoolbox_learn.policies.PolicyConfig`), ``expert``
  (:class:`octoolbox_learn.experts.ExpertConfig`), ``dagger``
  (:class:`octoolbox_learn.dagger.DaggerConfig`),
  ``train`` (:class:`octoolbox_learn.training.TrainConfig`); ``pinet`` is another name of
  ``policy`` for
  ``--policy pinet``. The fields are those of ``config.json``; ``policy.name`` and
  ``dagger.algo`` are chosen by ``--policy`` and ``--algo``, not searched.
- distributions: ``uniform:LOW:HIGH`` and ``loguniform:LOW:HIGH`` (real fields; loguniform
  needs ``0 < LOW``), ``randint:LOW:HIGH`` (integer fields; both ends included),
  ``choice:A,B,...`` (any field; ``none`` for an optional one).

Every trial is an ordinary ``octool imitate`` run directory, ``OUT/trials/<number>/``
(``octool evaluate OUT/trials/<number>`` works on it), trained by :func:`octoolbox_learn.dagger.run`
with the base configuration and the trial's sampled values. After each DAgger iteration the
trial reports the iteration's validation success rate (a fraction, ``metrics.jsonl``'s
``val_success``) to Tune, whose ASHA scheduler stops the trials that trail at its milestones
(time attribute: DAgger iterations completed; the first milestone at ``grace_period`` of
them). Ray Tune's own experiment state is kept in ``OUT/tune/``; the search request in
``OUT/search.json``.

A rerun of the same search with the same ``OUT`` resumes: Tune restores its experiment,
finished trials stay finished, and an unfinished or failed trial resumes its run directory
from its last completed iteration. ``OUT/tune.json`` (written atomically at the end) lists
every trial (sampled values, best validation success, iterations run, status) and names the
best trial, its run directory and its full configuration.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from octoolbox_learn.config import (
    ConfigError,
    apply,
    base_type,
    field_types,
    parse_value,
    split_entry,
    type_name,
)
from octoolbox_learn.dagger import RunConfig
from octoolbox_learn.runfiles import first_line, read_json, read_jsonl, write_json

DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")
METRIC = "val_success"  # validation success rate of the iteration, a fraction
TIME_ATTR = "dagger_iteration"  # DAgger iterations completed
EXPERIMENT = "tune"  # Tune's experiment directory under OUT


class SpaceError(ConfigError):
    """A search space entry, or the search request, cannot be used; the message is one line."""


@dataclasses.dataclass(frozen=True)
class Dimension:
    """One searched field.

    Attributes
    ----------
    field : str
        ``SECTION.FIELD`` with the section's real name (``policy``, not ``pinet``).
    distribution : str
        One of :data:`DISTRIBUTIONS`.
    values : tuple
        ``(low, high)`` for ``uniform``, ``loguniform`` and ``randint`` (both ends included),
        the candidates for ``choice``; in the field's type.
    """

    field: str
    distribution: str
    values: tuple[Any, ...]

    @property
    def text(self) -> str:
        """The entry as the command line writes it (canonical section name)."""
        sep = "," if self.distribution == "choice" else ":"
        args = sep.join("none" if v is None else str(v) for v in self.values)
        return f"{self.field}={self.distribution}:{args}"

    def domain(self) -> Any:
        """The Ray Tune sampling domain (``randint``'s upper end included)."""
        from ray import tune

        if self.distribution == "choice":
            return tune.choice(list(self.values))
        low, high = self.values
        if self.distribution == "randint":
            return tune.randint(low, high + 1)
        return getattr(tune, self.distribution)(low, high)


def parse_space(entries: Iterable[str], base: RunConfig) -> tuple[Dimension, ...]:
    """The dimensions of ``--space`` entries, checked against ``base``.

    Each entry is ``SECTION.FIELD=DISTRIBUTION:ARGS`` (module docstring). Every bound and
    every candidate is applied to ``base`` once, so a value the configuration refuses
    (``policy.hidden=randint:0:8``) is reported here, not by a failed trial.

    Raises
    ------
    SpaceError
        Naming the entry, the bad part and what is allowed: a malformed entry, an unknown
        section or field, a field given twice, an unknown distribution, a distribution that
        does not fit the field's type, bounds that are not numbers or not ordered, or a value
        the run configuration refuses.
    """
    types = field_types()
    dims: list[Dimension] = []
    for entry in entries:
        dim = _parse_entry(entry, types)
        if any(d.field == dim.field for d in dims):
            raise SpaceError(f"--space {entry!r}: {dim.field} is given twice")
        for value in dim.values:
            try:
                apply(base, {dim.field: value})
            except (TypeError, ValueError) as exc:
                raise SpaceError(
                    f"--space {entry!r}: {dim.field}={value!r} is refused: {first_line(exc)}"
                ) from None
        dims.append(dim)
    if not dims:
        raise SpaceError("give at least one --space SECTION.FIELD=DISTRIBUTION:ARGS")
    return tuple(dims)


def max_iterations(base: RunConfig, dims: Sequence[Dimension]) -> int:
    """The most DAgger iterations a trial can run (``dagger.iterations`` may be searched)."""
    for dim in dims:
        if dim.field == "dagger.iterations":
            return int(max(dim.values))
    return base.dagger.iterations


# ============================================================================ the search
def search(
    base: RunConfig,
    dims: Sequence[Dimension],
    out: str | os.PathLike,
    *,
    address: str = "local",
    samples: int,
    seed: int = 0,
    grace_period: int = 2,
    modules: Sequence[str] = (),
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run (or resume) the search on the Ray cluster ``address``; the summary (``tune.json``).

    Parameters
    ----------
    base : RunConfig
        Every trial's configuration before its sampled values (its ``seed`` is every trial's:
        trials differ only in the searched fields).
    dims : sequence of Dimension
        From :func:`parse_space`.
    out : path
        The search's directory; with ``address`` other than ``local`` an absolute path every
        node reaches (:func:`octoolbox_learn.execution.cluster.check_out_dir`).
    address : str
        The Ray cluster (:func:`octoolbox_learn.execution.cluster.connect`); connected for the
        search and
        closed.
    samples : int
        Trials (Tune's ``num_samples``).
    seed : int
        Seed of the sampling of the trials' values.
    grace_period : int
        DAgger iterations every trial runs before ASHA may stop it (>= 1; capped at the
        trials' iterations).
    modules : sequence of str
        Modules every trial imports first (``octool --module``: user plants and tasks).
    log : callable
        Receives one line per trial event.

    Returns
    -------
    dict
        What ``OUT/tune.json`` holds (:func:`summarize`).

    Raises
    ------
    SpaceError
        ``out`` holds a search with another request or other files, or ``grace_period`` < 1
        (checked before Ray starts).
    octoolbox_learn.execution.cluster.ClusterError
        From :func:`octoolbox_learn.execution.cluster.connect` and
        :func:`octoolbox_learn.execution.cluster.check_out_dir`, or ``base.device`` is ``cuda`` and
        the
        cluster has no GPU.
    """
    from octoolbox_learn.execution.cluster import (
        ClusterError,
        check_out_dir,
        connect,
        import_ray,
        task_resources,
    )

    import_ray()  # Ray missing: the ClusterError that names the extra
    # Tune's new console output prints a configuration box and TensorBoard hints even when
    # silent; the legacy one honours verbose=0 (this module logs its own lines)
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.basic_variant import BasicVariantGenerator

    out = check_out_dir(address, out)
    if not isinstance(grace_period, int) or grace_period < 1:
        raise SpaceError(f"grace period must be an integer >= 1 iteration; got {grace_period!r}")
    request = {"base": base.to_dict(), "space": [d.text for d in dims], "samples": samples,
               "seed": seed, "grace_period": grace_period}
    _check_request(out, request)
    with connect(address) as cluster:
        log(f"Ray cluster ({address}): {cluster.nodes} node(s), {cluster.cpus:g} CPUs, "
            f"{cluster.gpus:g} GPUs; {samples} trials")
        if base.device == "cuda" and cluster.gpus < 1:
            raise ClusterError(f"--device cuda: the cluster at --ray {address} has no GPU")
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "search.json", request)  # once there is a cluster to run it
        resources = task_resources(base.device)
        trainable = tune.with_resources(  # with_parameters puts its values in Ray's store
            tune.with_parameters(_trial, base=base.to_dict(), root=str(out),
                                 modules=tuple(modules), module_path=os.getcwd()),
            {"cpu": resources["num_cpus"], "gpu": resources["num_gpus"]},
        )
        experiment = out / EXPERIMENT
        if tune.Tuner.can_restore(str(experiment)):
            log(f"resuming the search in {str(experiment)!r}")
            tuner = tune.Tuner.restore(str(experiment), trainable, resume_unfinished=True,
                                       resume_errored=True)
        else:
            t_max = max_iterations(base, dims)
            scheduler = ASHAScheduler(time_attr=TIME_ATTR, metric=METRIC, mode="max",
                                      max_t=t_max, grace_period=min(grace_period, t_max))
            tuner = tune.Tuner(
                trainable,
                param_space={d.field: d.domain() for d in dims},
                tune_config=tune.TuneConfig(num_samples=samples, scheduler=scheduler,
                                            search_alg=BasicVariantGenerator(random_state=seed)),
                run_config=tune.RunConfig(name=EXPERIMENT, storage_path=str(out), verbose=0,
                                          callbacks=[_progress(log)],
                                          failure_config=tune.FailureConfig(max_failures=2)),
            )
        grid = tuner.fit()
    trials = []
    for result in grid:
        trial_id = (result.metrics or {}).get("trial_id") or _trial_id(result.path)
        error = None if result.error is None else first_line(result.error)
        trials.append({"trial": trial_name(trial_id), "params": dict(result.config),
                       "error": error})
    summary = summarize(out, trials)
    write_json(out / "tune.json", summary)
    return summary


def summarize(out: Path, trials: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The search's summary from the trials' run directories.

    ``trials``: ``{"trial", "params", "error"}`` per trial. Best validation success and
    iterations run come from each run's ``metrics.jsonl``; the best trial is the one with
    the highest best validation success, then the lowest validation cost at it. A trial's
    status is ``"error"`` (Tune's error in ``"error"``), ``"stopped"`` (by ASHA, before its
    configured iterations) or ``"finished"``.
    """
    base = RunConfig.from_dict(read_json(out / "search.json")["base"])
    rows = []
    for trial in sorted(trials, key=lambda t: t["trial"]):
        run_dir = Path("trials") / trial["trial"]
        metrics = _metrics(out / run_dir)
        top = max(metrics, key=_rank, default=None)
        planned = apply(base, trial["params"]).dagger.iterations
        status = "error" if trial["error"] else "stopped" if len(metrics) < planned else "finished"
        rows.append({
            "trial": trial["trial"], "run_dir": str(run_dir), "params": trial["params"],
            "best_val_success": None if top is None else top["val_success"],
            "best_val_cost": None if top is None else top["val_cost"],
            "best_iteration": None if top is None else top["iteration"],
            "iterations": len(metrics),
            "status": status,
            "error": trial["error"],
        })
    scored = [r for r in rows if r["best_val_success"] is not None]
    best = max(scored, key=lambda r: _rank({"val_success": r["best_val_success"],
                                            "val_cost": r["best_val_cost"]}), default=None)
    summary: dict[str, Any] = {"metric": METRIC, "mode": "max", "trials": rows, "best": None}
    if best is not None:
        config = read_json(out / best["run_dir"] / "config.json")
        summary["best"] = {"trial": best["trial"], "run_dir": best["run_dir"],
                           "params": best["params"], "val_success": best["best_val_success"],
                           "val_cost": best["best_val_cost"], "config": config}
    return summary


def summary_table(summary: dict[str, Any]) -> str:
    """The trials as a text table (trial, sampled values, best validation success, iterations)."""
    fields = sorted({k for r in summary["trials"] for k in r["params"]})
    head = ["trial", *fields, "best val success", "iterations", "status"]
    lines = []
    for r in summary["trials"]:
        success = r["best_val_success"]
        lines.append([r["trial"], *(_short(r["params"].get(f)) for f in fields),
                      "-" if success is None else f"{success:.1%}", str(r["iterations"]),
                      r["status"]])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines, strict=True)]
    text = ["  ".join(str(x).ljust(w) for x, w in zip(row, widths, strict=True)).rstrip()
            for row in (head, *lines)]
    best = summary["best"]
    if best is not None:
        text.append(f"best: trial {best['trial']} ({best['val_success']:.1%} validation "
                    f"success), run directory {best['run_dir']}")
    return "\n".join(text)


# ============================================================================ inside a trial
def _trial(params: dict[str, Any], *, base: dict[str, Any], root: str,
           modules: tuple[str, ...], module_path: str) -> None:
    """One trial (runs in a Ray worker): an imitation run reporting every iteration to Tune."""
    from ray import tune

    from octoolbox.plants import import_user_modules
    from octoolbox_learn.dagger import run

    import_user_modules(modules, module_path)
    run_dir = Path(root) / "trials" / trial_name(tune.get_context().get_trial_id())
    metrics_path = run_dir / "metrics.jsonl"

    def report(row: dict[str, Any]) -> None:
        tune.report({METRIC: row["val_success"], "val_cost": row["val_cost"],
                     TIME_ATTR: row["iteration"] + 1})

    resume = (run_dir / "config.json").exists()
    for row in _metrics(run_dir) if resume else []:  # iterations before a restart
        report(row)

    def hook(stage: str, iteration: int) -> None:
        if stage == "committed":
            row = read_jsonl(metrics_path)[-1]
            assert row["iteration"] == iteration, (row, iteration)
            report(row)

    run(apply(RunConfig.from_dict(base), params), run_dir, resume=resume, progress=False,
        hook=hook, log=lambda line: print(line, flush=True))


# ============================================================================ helpers
def _parse_entry(entry: str, types: dict[str, Any]) -> Dimension:
    try:
        field, spec = split_entry(entry, types, "DISTRIBUTION:ARGS",
                                  "train.lr=loguniform:1e-4:3e-3")
    except ConfigError as exc:
        raise SpaceError(f"--space {exc}") from None
    kind = types[field]
    distribution, colon, args = spec.partition(":")
    if distribution not in DISTRIBUTIONS:
        raise SpaceError(f"--space {entry!r}: unknown distribution {distribution!r}; allowed: "
                         f"{', '.join(DISTRIBUTIONS)}")
    plain, _ = base_type(kind)
    if distribution == "choice":
        if not colon or not args.strip():
            raise SpaceError(f"--space {entry!r}: choice needs candidates, choice:A,B,...")
        values = tuple(_value(v.strip(), kind, entry) for v in args.split(","))
        return Dimension(field, distribution, values)
    numeric = {"randint": (int,), "uniform": (float,), "loguniform": (float,)}[distribution]
    if plain not in numeric:
        fits = {int: "randint or choice", float: "uniform, loguniform or choice"}.get(
            plain, "choice")
        raise SpaceError(f"--space {entry!r}: {field} is {type_name(plain)}: use {fits}")
    bounds = args.split(":")
    if len(bounds) != 2:
        raise SpaceError(f"--space {entry!r}: {distribution} takes two bounds, "
                         f"{distribution}:LOW:HIGH; got {args!r}")
    low, high = (_value(b.strip(), plain, entry) for b in bounds)
    if not low < high:
        raise SpaceError(f"--space {entry!r}: LOW {low!r} must be below HIGH {high!r}")
    if distribution == "loguniform" and not low > 0:
        raise SpaceError(f"--space {entry!r}: loguniform needs 0 < LOW; got {low!r}")
    return Dimension(field, distribution, (low, high))


def _value(text: str, kind: Any, entry: str) -> Any:
    try:
        return parse_value(text, kind, f"--space {entry!r}")
    except ConfigError as exc:
        raise SpaceError(str(exc)) from None


def _rank(row: dict[str, Any]) -> tuple[float, float]:
    cost = row.get("val_cost")
    return (row["val_success"], -(cost if cost is not None else math.inf))


def _metrics(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / "metrics.jsonl"
    return read_jsonl(path) if path.exists() else []


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def trial_name(trial_id: str) -> str:
    """A trial's name and run directory: its sample number in Tune's id (``abcde_00003`` ->
    ``00003``). The same search (same seed) samples the same values under the same number,
    so a search started again from scratch (its driver killed before Tune saved any state)
    finds and resumes its earlier runs."""
    match = re.search(r"_(\d{5,})$", trial_id)
    return match.group(1) if match else trial_id


def _trial_id(path: str) -> str:
    """The trial id (``abcde_00000``) in a Tune trial directory's name."""
    match = re.search(r"_([0-9a-f]{5}_\d{5})", Path(path).name)
    if match is None:
        raise RuntimeError(f"cannot tell the trial of Tune's directory {path!r}")
    return match.group(1)


def _check_request(out: Path, request: dict[str, Any]) -> None:
    """Refuse an ``out`` that holds another search, or files of something else."""
    saved_path = out / "search.json"
    if saved_path.exists():
        saved = read_json(saved_path)
        if saved != request:
            keys = sorted(k for k in request if saved.get(k) != request[k])
            raise SpaceError(f"{str(out)!r} holds a search with another {', '.join(keys)}; "
                             f"rerun it as it was to resume it, or choose another --out")
    elif out.is_dir() and any(out.iterdir()):
        raise SpaceError(f"{str(out)!r} is not empty and holds no search; choose a new or "
                         f"empty --out")


def _progress(log: Callable[[str], None]) -> Any:
    """A Tune callback that logs one line per reported iteration and per finished trial."""
    from ray.tune import Callback

    class Progress(Callback):
        def on_trial_result(self, iteration, trials, trial, result, **info):
            log(f"trial {trial_name(trial.trial_id)}: iteration {result[TIME_ATTR]}, "
                f"validation success {result[METRIC]:.1%}")

        def on_trial_complete(self, iteration, trials, trial, **info):
            log(f"trial {trial_name(trial.trial_id)} finished")

        def on_trial_error(self, iteration, trials, trial, **info):
            log(f"trial {trial_name(trial.trial_id)} failed (Tune retries it up to twice)")

    return Progress()
