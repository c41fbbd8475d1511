"""``octoolbox_learn.config``: presets as data resolve as the code they replaced did, defaults
derive
from the task, and one ``SECTION.FIELD=VALUE`` parser with errors that name the entry."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from octoolbox.protocol.tasks import ExpertSettings, make_task
from octoolbox_learn.config import (
    COLLECT_NOISE_FRACTION,
    ConfigError,
    apply,
    flatten,
    parse_overrides,
    resolve,
    task_defaults,
)
from octoolbox_learn.dagger import RunConfig

ROOT = Path(__file__).resolve().parents[2]
RUNS = ROOT / "results" / "reproduction" / "runs"
# What learn.presets.resolve (the tables this module replaced) gave for every (preset, task,
# policy), written by that code at commit 8ea1288 before it was removed (the file says so).
GOLDEN = json.loads((ROOT / "tests" / "data" / "resolved_configs.json").read_text())
PLANT_OF = {"circle": "quad", "fig8": "quad", "swingup": "cartpole"}


@pytest.mark.parametrize("key", sorted(GOLDEN["configs"]))
def test_presets_as_data_resolve_to_what_the_tables_resolved_to(key):
    preset, task, policy = key.split("/")
    expected = RunConfig.from_dict(GOLDEN["configs"][key])  # the old flat format, read
    assert resolve(PLANT_OF[task], task, policy, preset) == expected


# Differences between a committed Table 1 run's config.json and what `octool imitate
# --print-config` gives for its (task, policy, preset), each explained:
EXPLAINED = {
    # trained with `--rollout-dtype bfloat16` (today --set policy.planner.dtype=bfloat16) on a
    # CPU with AMX: a command-line choice, not the preset's
    "circle-pinet": {"policy.planner.dtype": "bfloat16"},
    "fig8-pinet": {"policy.planner.dtype": "bfloat16"},
    # config.json written before the planner's noise was in input units: 0.5 fitted control
    # scales (u_scale 2.5 N) is the preset's 1.25 N (octoolbox_learn.policies.load_policy converts
    # it)
    "swingup-pinet": {"policy.planner.noise_std": 0.5},
}


@pytest.mark.parametrize("run", sorted(p.name for p in RUNS.iterdir()) if RUNS.exists() else [])
def test_print_config_reproduces_every_committed_runs_config(run):
    from click.testing import CliRunner

    from octoolbox_cli.imitate import imitate

    saved = RunConfig.from_dict(json.loads((RUNS / run / "config.json").read_text()))
    args = ["--plant", saved.plant, "--task", saved.task, "--policy", saved.policy.name,
            "--preset", saved.preset, "--seed", str(saved.seed), "--print-config"]
    result = CliRunner().invoke(imitate, args)
    assert result.exit_code == 0, result.output
    printed = flatten(json.loads(result.output))
    wanted = flatten(saved.to_dict())
    diff = {k: wanted[k] for k in wanted if printed.get(k) != wanted[k]}
    assert diff == EXPLAINED.get(run, {})


def test_defaults_derive_from_the_task_not_its_name():
    task = make_task("cartpole", "swingup")
    renamed = task.__class__(**{**task.__dict__, "name": "anything",
                                "expert": "ilqg",
                                "expert_settings": {"ilqg": ExpertSettings(horizon=33)}})
    d = task_defaults(renamed, "pinet")
    assert d["expert.name"] == "ilqg" and d["expert.horizon"] == 33
    assert d["dagger.collect_noise_std"] == pytest.approx(COLLECT_NOISE_FRACTION * 40.0)
    assert d["train.batch_size"] == 64 and task_defaults(renamed, "rnn")["train.batch_size"] == 16
    # planner noise of 20 % of each input's range, two planning iterations on noise drawn at
    # 2^k - 1 below H / 2 and at H - 1 (by hand)
    assert "policy.planner.noise_std" not in d and d["policy.planner.noise_fraction"] == 0.2
    assert d["policy.planner.iterations"] == 2
    assert d["policy.planner.noise_knots"] == (0, 1, 3, 7, 15, 32)
    assert "policy.planner.iterations" not in task_defaults(renamed, "mpc-fnn")


@pytest.mark.parametrize("horizon, knots", [(1, (0,)), (2, (0, 1)), (5, (0, 1, 4)),
                                            (20, (0, 1, 3, 7, 19)), (64, (0, 1, 3, 7, 15, 31, 63))])
def test_noise_knots_are_dense_early_and_end_at_the_horizon(horizon, knots):
    from octoolbox_learn.policies.pinet import noise_knots

    assert noise_knots(horizon) == knots


def test_overrides_parse_to_typed_values_and_apply():
    values = parse_overrides(["train.lr=0.003", "policy.planner.noise_knots=0,4,19",
                              "train.lr_min=none", "policy.planner.antithetic=true",
                              "dagger.iterations=4"])
    assert values == {"train.lr": 0.003, "policy.planner.noise_knots": (0, 4, 19),
                      "train.lr_min": None, "policy.planner.antithetic": True,
                      "dagger.iterations": 4}
    config = resolve("cartpole", "swingup", "pinet", overrides=values)
    assert config.policy.planner.noise_knots == (0, 4, 19) and config.train.lr == 0.003
    assert apply(config, {"train.epochs": 9}).train.epochs == 9


@pytest.mark.parametrize("entry, message", [
    ("train.lr", "write SECTION.FIELD=VALUE"),
    ("model.lr=1", "unknown section 'model'; allowed: policy, expert, dagger, train"),
    ("train.rate=1", "train has no field 'rate'"),
    ("train.epochs=2.5", "'2.5' is not an integer"),
    ("train.lr=inf", "'inf' is not a finite number"),
    ("policy.planner.antithetic=yes", "'yes' is not true or false"),
    ("dagger.algo=dagger", "dagger.algo is chosen by --algo"),
])
def test_bad_overrides_name_the_entry_and_what_is_allowed(entry, message):
    with pytest.raises(ConfigError) as info:
        parse_overrides([entry])
    assert message in str(info.value) and repr(entry) in str(info.value)


def test_values_the_dataclasses_refuse_name_the_field():
    with pytest.raises(ValueError, match="policy 'fnn' does not plan"):
        resolve("cartpole", "swingup", "fnn", overrides={"policy.planner.samples": 10})
    with pytest.raises(ValueError, match="train.sequence_noise_std applies to the MPC-type"):
        resolve("cartpole", "swingup", "fnn", overrides={"train.sequence_noise_std": 0.3})
    with pytest.raises(ValueError, match="'cartpole' task 'swingup' has none"):
        resolve("cartpole", "swingup", "fnn", overrides={"dagger.collect_x0_offset": 0.5})
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        resolve("cartpole", "swingup", "fnn", "fast")


def test_resolve_is_a_short_function_over_data():
    """What a run resolves to lives in the data (task defaults, preset entries), not in
    branches of :func:`resolve` (issue 24: at most 40 lines)."""
    import inspect

    from octoolbox_learn.config import resolve

    assert len(inspect.getsource(resolve).splitlines()) <= 40
