"""A run's configuration as data: defaults derived from the task, presets as small named
overrides, and the one ``SECTION.FIELD=VALUE`` parser.

:func:`resolve` builds the :class:`octoolbox_learn.dagger.RunConfig` of one (plant, task, policy,
preset) from three layers, each a flat mapping ``{"SECTION.FIELD": value}`` applied over the
one before (``policy.planner.noise_std`` for a nested field):

1. :func:`task_defaults`, derived from the task and the policy, for any registered task: the
   task's expert and its horizon (:meth:`octoolbox.protocol.tasks.Task.settings_of`), the policy's
   default algorithm and minibatch size, collection noise as a fraction
   (:data:`COLLECT_NOISE_FRACTION`) of the mean input range; PI-Net's planner noise as a
   fraction of each input's range, its noise knots and iterations (the policy's own
   defaults, :meth:`octoolbox_learn.policies.base.Policy.task_defaults`);
   the scales are fitted on the data;
2. the preset's entries (:data:`PRESET_ENTRIES`) that match the preset, the policy and the
   task, in order: the sizes of ``paper`` (the protocol), ``quick`` (a CPU) and ``smoke``
   (the pipeline runs), and the recipes of the paper's three tasks, each named by the
   section of docs/reproduction.md that says why;
3. the user's overrides (``octool imitate --set SECTION.FIELD=VALUE``, :func:`parse_overrides`).

Validation happens once, in the dataclasses (and, for what needs the task, in
:func:`check_task`).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from octoolbox.checks import check_choice
from octoolbox.protocol.tasks import Task, canonical_plant, make_task, mean_input_range
from octoolbox_learn.dagger import RunConfig, default_algorithm
from octoolbox_learn.names import POLICY_NAMES, PRESETS
from octoolbox_learn.policies import PolicySpec, policy_class
from octoolbox_learn.policies.base import PlannerConfig, check_noise_knots

COLLECT_NOISE_FRACTION = 0.05
"""Default std of the control noise injected while collecting (DART), as a fraction of the
mean input range ``u_max - u_min``: data a little off the expert's own states, for tasks of
the user's (the paper's tasks set theirs in :data:`PRESET_ENTRIES`)."""

SECTIONS = ("policy", "expert", "dagger", "train")
"""The sections of a :class:`octoolbox_learn.dagger.RunConfig` a ``SECTION.FIELD`` can name."""

FIXED_FIELDS = {"policy.name": "--policy", "dagger.algo": "--algo"}
"""Fields chosen by options of their own, not by ``SECTION.FIELD=VALUE``."""


class ConfigError(ValueError):
    """A ``SECTION.FIELD=VALUE`` entry cannot be used; the message is one line."""


@dataclasses.dataclass(frozen=True)
class PresetEntry:
    """One named override of a preset: ``values`` for the runs it selects.

    ``presets`` the presets it belongs to; ``policies`` and ``tasks`` (``"PLANT/TASK"``)
    select the runs (``None``: every one); ``why`` names the section of
    docs/reproduction.md that gives the reason.
    """

    why: str
    presets: tuple[str, ...]
    values: Mapping[str, Any]
    policies: tuple[str, ...] | None = None
    tasks: tuple[str, ...] | None = None

    def matches(self, preset: str, policy: str, task: str) -> bool:
        return (preset in self.presets and (self.policies is None or policy in self.policies)
                and (self.tasks is None or task in self.tasks))


_ALL, _QUICK, _QUAD = PRESETS, ("quick", "smoke"), ("quad/circle", "quad/fig8")
PAPER_TASKS = ("quad/circle", "quad/fig8", "cartpole/swingup")
# the paper's tasks set noise_std; noise_fraction keeps the value their committed files hold
_QUAD_PLANNER = {"policy.planner.noise_fraction": 0.05,
                 "policy.planner.antithetic": True, "policy.planner.cost_init": "zero",
                 "policy.planner.noise_knots": (0, 1, 3, 7, 19),
                 "policy.planner.cost_inputs": "paper", "policy.planner.iterations": 2}
_MPC_FNN_RECIPE = {"dagger.collect_x0_offset": 0.5, "expert.reference_timing": "path",
                   "policy.control_scaling": "whitened"}

PRESET_ENTRIES: tuple[PresetEntry, ...] = (
    PresetEntry("The protocol", ("paper",), {"dagger.iterations": 23, "train.epochs": 500}),
    PresetEntry("The protocol", ("paper",), {"train.epochs": 100}, ("pinet",)),
    PresetEntry("The quick preset", _QUICK, {"dagger.iterations": 10, "train.epochs": 100}),
    PresetEntry("The quick preset", _QUICK, {"train.epochs": 3}, ("pinet",)),
    PresetEntry("The quick preset", ("quick",), {"train.epochs": 300}, ("mpc-fnn",)),
    PresetEntry("The quick preset", _QUICK, {"train.lr": 3e-3, "train.lr_min": 1e-5},
                ("mpc-fnn",)),
    PresetEntry("The quick preset", ("quick",), {"train.max_steps": 5000}, ("mpc-rnn",)),
    PresetEntry("PI-Net's training budget", ("quick",), {"train.max_steps": 600,
                                                          "dagger.iterations": 5}, ("pinet",)),
    PresetEntry("PI-Net's training budget", ("quick",), {"dagger.iterations": 10}, ("pinet",),
                PAPER_TASKS),
    PresetEntry("PI-Net's training budget", ("quick",), {"train.max_steps": None}, ("pinet",),
                ("cartpole/swingup",)),
    PresetEntry("The quick preset", ("quick",), {"train.max_steps": 1500}, ("pinet",), _QUAD),
    PresetEntry("The protocol", _ALL, {"dagger.collect_noise_std": 0.0}, None, PAPER_TASKS),
    PresetEntry("Collection noise", _QUICK, {"dagger.collect_noise_std": 0.5,
                                              "dagger.normalizer_relative_floor": 0.1,
                                              "dagger.state_bound": 20.0}, None, _QUAD),
    PresetEntry("Failed variants", _QUICK, {"dagger.collect_x0_offset": 0.5}, ("mpc-rnn",),
                ("quad/fig8",)),
    PresetEntry("Whitened controls", _QUICK, _MPC_FNN_RECIPE, ("mpc-fnn",), _QUAD),
    PresetEntry("Altitude in the data", _QUICK, {"dagger.collect_x0_offset": 0.25,
                                                  "dagger.collect_x0_axes": "z"},
                ("pinet",), ("quad/circle",)),
    PresetEntry("The expert timed by the path", _QUICK, _MPC_FNN_RECIPE, ("pinet",),
                ("quad/fig8",)),
    PresetEntry("PI-Net's planner", _ALL, {"policy.planner.antithetic": True,
                                           "policy.planner.cost_init": "zero"}, ("pinet",)),
    PresetEntry("PI-Net's planner", _ALL, {"policy.planner.noise_std": 1.25,
                                           "policy.planner.noise_fraction": 0.05,
                                           "policy.planner.antithetic": False,
                                           "policy.planner.cost_init": "uniform",
                                           "policy.planner.iterations": 1,
                                           "policy.planner.noise_knots": ()}, ("pinet",),
                ("cartpole/swingup",)),
    PresetEntry("PI-Net's planner", _ALL, {"policy.planner.noise_std": 1.0, **_QUAD_PLANNER},
                ("pinet",), _QUAD),
    PresetEntry("The smoke preset", ("smoke",), {"dagger.iterations": 2, "dagger.episodes": 8,
                                                  "dagger.val_episodes": 8, "train.epochs": 2,
                                                  "train.max_steps": 20}),
    PresetEntry("The smoke preset", ("smoke",), {"train.epochs": 1}, ("pinet",)),
)
"""The presets as data, applied in order over :func:`task_defaults` (later entries win)."""


def resolve(plant: str, task: str | Task, policy: str, preset: str = "quick", *,
            algo: str | None = None, overrides: Mapping[str, Any] | Iterable[str] = (),
            seed: int = 0, device: str = "cpu") -> RunConfig:
    """The validated configuration of one run.

    ``task`` is a registered task's name or the :class:`~octoolbox.protocol.tasks.Task` itself
    (built once by the caller, e.g. ``make_task(plant, name)``); ``overrides`` a mapping
    ``{"SECTION.FIELD": value}`` or ``SECTION.FIELD=VALUE`` strings (:func:`parse_overrides`).
    """
    check_choice(preset, "preset", PRESETS)
    check_choice(policy, "policy", POLICY_NAMES)
    built = task if isinstance(task, Task) else make_task(plant, task)
    plant = canonical_plant(plant)
    values = task_defaults(built, policy)
    for entry in PRESET_ENTRIES:
        if entry.matches(preset, policy, f"{plant}/{built.name}"):
            values.update(entry.values)
    if algo is not None:
        values["dagger.algo"] = algo
    if not isinstance(overrides, Mapping):
        overrides = parse_overrides(overrides)
    values.update(overrides)
    head = {"plant": plant, "task": built.name, "preset": preset, "seed": seed, "device": device}
    config = build(head, values)
    check_task(config, built)
    return config


def task_defaults(task: Task, policy: str) -> dict[str, Any]:
    """``{"SECTION.FIELD": value}`` derived from ``task`` and ``policy`` alone (no name
    looked up): the task's expert and horizon, the policy's algorithm and minibatch size,
    collection noise of :data:`COLLECT_NOISE_FRACTION` of the mean input range, and the
    policy's own (:meth:`octoolbox_learn.policies.base.Policy.task_defaults`: PI-Net's planner,
    :meth:`octoolbox_learn.policies.pinet.PINet.task_defaults`)."""
    span = mean_input_range(task.plant)
    noise = 0.0 if span is None else COLLECT_NOISE_FRACTION * span
    horizon = task.settings_of(task.expert).horizon
    cls = policy_class(policy)
    return {"policy.name": policy, "expert.name": task.expert, "expert.horizon": horizon,
            "dagger.algo": default_algorithm(policy), "dagger.collect_noise_std": noise,
            "train.batch_size": cls.batch_size, **cls.task_defaults(horizon)}


def build(head: Mapping[str, Any], values: Mapping[str, Any]) -> RunConfig:
    """The :class:`RunConfig` of ``head`` (plant, task, preset, seed, device) and the flat
    ``values`` (``"SECTION.FIELD"`` or ``"policy.planner.FIELD"`` -> value)."""
    d: dict[str, Any] = {**head, **{section: {} for section in SECTIONS}}
    for key, value in values.items():
        *path, name = key.split(".")
        node = d
        for part in path:
            node = node.setdefault(part, {})
        node[name] = value
    return RunConfig.from_dict(d)


def apply(base: RunConfig, values: Mapping[str, Any]) -> RunConfig:
    """``base`` with ``{"SECTION.FIELD": value}`` replaced (validated by the dataclasses)."""
    d = base.to_dict()
    head = {k: d[k] for k in ("plant", "task", "preset", "seed", "device")}
    return build(head, {**flatten(d), **values})


def flatten(d: Mapping[str, Any]) -> dict[str, Any]:
    """``{"SECTION.FIELD": value}`` of a configuration's dict (:meth:`RunConfig.to_dict`)."""
    out: dict[str, Any] = {}
    for section in SECTIONS:
        for name, value in d[section].items():
            if isinstance(value, Mapping):
                out.update({f"{section}.{name}.{k}": v for k, v in value.items()})
            elif value is not None or name != "planner":
                out[f"{section}.{name}"] = value
    return out


def field_types() -> dict[str, Any]:
    """``{"SECTION.FIELD": type}`` of every settable field (types as annotated), the
    planner's as ``policy.planner.FIELD``."""
    hints = typing.get_type_hints(RunConfig)
    out: dict[str, Any] = {}
    for section in SECTIONS:
        for name, kind in typing.get_type_hints(hints[section]).items():
            if name == "planner":
                for sub, sub_kind in typing.get_type_hints(PlannerConfig).items():
                    out[f"{section}.planner.{sub}"] = sub_kind
            elif f"{section}.{name}" not in FIXED_FIELDS:
                out[f"{section}.{name}"] = kind
    return out


def parse_overrides(entries: Iterable[str]) -> dict[str, Any]:
    """``{"SECTION.FIELD": value}`` of ``SECTION.FIELD=VALUE`` strings, each value in its
    field's type (``none`` for an optional field's None, ``true``/``false``, tuples as
    comma-separated lists). Raises :class:`ConfigError` naming the entry and what is allowed.
    """
    types = field_types()
    out: dict[str, Any] = {}
    for entry in entries:
        field, text = split_entry(entry, types, "VALUE", "train.lr=0.003")
        if field in out:
            raise ConfigError(f"--set {entry!r}: {field} is given twice")
        out[field] = parse_value(text.strip(), types[field], f"--set {entry!r}")
    return out


def split_entry(entry: str, types: Mapping[str, Any], what: str, example: str
                ) -> tuple[str, str]:
    """``(field, text)`` of ``FIELD=TEXT``, with ``FIELD`` checked against ``types``."""
    key, eq, text = entry.partition("=")
    field = key.strip()
    section = field.partition(".")[0]
    if not eq or "." not in field:
        raise ConfigError(f"{entry!r}: write SECTION.FIELD={what}, e.g. {example}")
    if section not in SECTIONS:
        raise ConfigError(f"{entry!r}: unknown section {section!r}; allowed: "
                          f"{', '.join(SECTIONS)}")
    if field in FIXED_FIELDS:
        raise ConfigError(f"{entry!r}: {field} is chosen by {FIXED_FIELDS[field]}")
    if field not in types:
        names = ", ".join(k.split(".", 1)[1] for k in types if k.startswith(section + "."))
        raise ConfigError(f"{entry!r}: {section} has no field {field.split('.', 1)[1]!r}; "
                          f"allowed: {names}")
    return field, text


def base_type(kind: Any) -> tuple[Any, bool]:
    """``(type, optional)`` of an annotation such as ``float | None``."""
    args = typing.get_args(kind)
    if args and type(None) in args:
        return next(a for a in args if a is not type(None)), True
    return kind, False


def type_name(kind: Any) -> str:
    """How a message names the values of ``kind``."""
    return {int: "an integer", float: "a real number", str: "text", bool: "true or false"}.get(
        kind, "a comma-separated list of integers" if typing.get_origin(kind) is tuple
        else getattr(kind, "__name__", str(kind)))


def parse_value(text: str, kind: Any, where: str) -> Any:
    """``text`` as a value of annotation ``kind``; :class:`ConfigError` naming ``where``."""
    kind, optional = base_type(kind)
    if optional and text.lower() == "none":
        return None
    try:
        if typing.get_origin(kind) is tuple:
            return tuple(int(v) for v in text.split(",") if v.strip())
        if kind is bool:
            if text.lower() not in ("true", "false"):
                raise ValueError(text)
            return text.lower() == "true"
        value = kind(text) if kind in (int, str) else float(text)
    except ValueError:
        raise ConfigError(f"{where}: {text!r} is not {type_name(kind)}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where}: {text!r} is not a finite number")
    return value


def check_task(config: RunConfig, task: Task) -> None:
    """``ValueError`` for settings ``task`` cannot take: offsets without a position, a
    reference preview without a reference, a path-timed expert without a path, noise knots
    past the horizon."""
    where = f"plant {config.plant!r} task {task.name!r}"
    if config.dagger.collect_x0_offset and not task.position_indices:
        raise ValueError(f"dagger.collect_x0_offset={config.dagger.collect_x0_offset} m needs a "
                         f"task whose state has a position; {where} has none")
    if config.policy.reference_preview:
        PolicySpec.from_task(task, config.expert.horizon, config.policy.reference_preview)
    if config.expert.reference_timing == "path" and task.path_time_fn is None:
        raise ValueError(f"expert.reference_timing='path': {where} has no path to re-time its "
                         f"reference to; allowed: 'clock'")
    if config.policy.planner is not None:
        check_noise_knots(config.policy.planner.noise_knots, config.expert.horizon)
