"""``octool imitate``: usage errors and a refused resume."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner

from octoolbox_cli.imitate import imitate

S = "--set"


@pytest.mark.parametrize("args, message", [
    (["--policy", "fnn", "--algo", "mpc-dagger"], "'mpc-dagger' trains sequence policies"),
    (["--policy", "mpc-fnn", "--algo", "dagger"], "'dagger' trains reactive"),
    (["--policy", "fnn", S, "policy.planner.samples=10"], "policy 'fnn' does not plan"),
    (["--policy", "pinet", S, "policy.planner.dtype=float16"],
     "policy.planner.dtype must be one of 'float32', 'bfloat16'; got 'float16'"),
    (["--policy", "fnn", "--plant", "quad", "--task", "swingup"], "not a task of 'quad'"),
    (["--policy", "fnn", "--plant", "quad2d"], "unknown plant 'quad2d'; plants with tasks: quad,"),
    (["--policy", "cnn"], "Invalid value for '--policy'"),
    (["--policy", "fnn", S, "dagger.collect_noise_std=-1"], "collect_noise_std must be a number"),
    (["--policy", "pinet", S, "policy.planner.noise_std=0"], "noise_std must be a finite number"),
    (["--policy", "fnn", S, "dagger.collect_x0_offset=0.5"], "'cartpole' task 'swingup' has none"),
    (["--policy", "fnn", S, "policy.planner"], "write SECTION.FIELD=VALUE"),
    (["--policy", "fnn", S, "pinet.samples=3"], "unknown section 'pinet'; allowed: policy,"),
    (["--policy", "fnn", S, "train.rate=3"], "train has no field 'rate'; allowed: epochs,"),
    (["--policy", "fnn", S, "train.epochs=many"], "'many' is not an integer"),
    (["--policy", "fnn", S, "policy.name=rnn"], "policy.name is chosen by --policy"),
    (["--policy", "fnn", S, "train.epochs=3", S, "train.epochs=4"], "train.epochs is given twice"),
    (["--policy", "fnn", "--plant", "quad", S, "dagger.collect_x0_axes=x"],
     "collect_x0_axes must be one of 'xyz', 'xy', 'z'"),
    (["--policy", "pinet", S, "policy.planner.iterations=0"], "must be a positive integer"),
    (["--policy", "pinet", S, "policy.planner.antithetic=true", S, "policy.planner.samples=9"],
     "even number of samples"),
    (["--policy", "pinet", S, "policy.planner.noise_knots=0,x"],
     "is not a comma-separated list of integers"),
    (["--policy", "pinet", S, "policy.planner.noise_knots=0,5"], "must end at the last step H - 1"),
    (["--policy", "fnn", S, "train.sequence_noise_std=0.3"], "applies to the MPC-type policies"),
    (["--policy", "rnn", S, "train.first_control_weight=10"], "applies to the MPC-type policies"),
    (["--policy", "fnn", S, "policy.reference_preview=1"], "task 'swingup' has nr = 0"),
    (["--policy", "mpc-rnn", S, "expert.reference_timing=path"], "has no path to re-time"),
])
def test_usage_errors(tmp_path, args, message):
    result = CliRunner().invoke(imitate, [*args, "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    assert message in result.output


def test_resume_with_a_different_config_is_refused(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    from octoolbox_learn.config import resolve

    saved = resolve("cartpole", "swingup", "fnn", "quick", algo="dagger").to_dict()
    (out / "config.json").write_text(json.dumps(saved))
    result = CliRunner().invoke(
        imitate, ["--policy", "fnn", "--set", "train.epochs=7", "--out", str(out), "--resume",
                  "--quiet"]
    )
    assert result.exit_code == 2, result.output
    assert "train.epochs: run dir has 100, requested 7" in result.output
    result = CliRunner().invoke(imitate, ["--policy", "fnn", "--out", str(out), "--quiet"])
    assert result.exit_code == 2 and "pass --resume" in result.output


def resolved(*args: str) -> dict:
    """The configuration ``octool imitate ... --print-config`` prints (nothing is trained)."""
    result = CliRunner().invoke(imitate, [*args, "--print-config"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_print_config_shows_the_run_config_and_writes_nothing(tmp_path):
    from octoolbox_learn.config import resolve

    out = tmp_path / "r"
    printed = resolved("--policy", "fnn", "--set", "train.epochs=7", "--seed", "3", "--out",
                       str(out))
    assert not out.exists()
    # what a run writes to config.json: the preset with the two options applied
    expected = resolve("cartpole", "swingup", "fnn", "quick", algo="dagger",
                       overrides={"train.epochs": 7}, seed=3)
    assert printed == json.loads(json.dumps(expected.to_dict()))
    assert printed["train"]["epochs"] == 7 and printed["seed"] == 3
    assert resolved("--policy", "fnn") == resolved("--policy", "fnn", "--seed", "0")  # no --out
    result = CliRunner().invoke(imitate, ["--policy", "fnn"])
    assert result.exit_code == 2 and "Missing option '--out'" in result.output


def test_collect_noise_option_reaches_the_run_config():
    quick = resolved("--plant", "quad", "--task", "circle", "--policy", "fnn")["dagger"]
    assert quick["collect_noise_std"] == 0.5  # the quick preset's, on the quadcopter
    dagger = resolved("--plant", "quad", "--task", "circle", "--policy", "fnn",
                      "--set", "dagger.collect_noise_std=0")["dagger"]
    assert dagger["collect_noise_std"] == 0.0 and dagger["state_bound"] == 20.0


def test_rollout_dtype_option_reaches_the_policy(tmp_path):
    from octoolbox.protocol.tasks import make_task
    from octoolbox_learn.dagger import RunConfig, spec_for
    from octoolbox_learn.policies import build_policy, load_policy

    printed = resolved("--policy", "pinet", "--set", "policy.planner.dtype=bfloat16")
    assert printed["policy"]["planner"]["dtype"] == "bfloat16"
    assert resolved("--policy", "pinet")["policy"]["planner"]["dtype"] == "float32"
    # the policy built from that configuration runs, and saves, its rollout in bfloat16
    config = RunConfig.from_dict(printed)
    policy = build_policy(spec_for(config, make_task("cartpole")), config.policy, seed=0)
    torch.save(policy.checkpoint(), tmp_path / "policy.pt")
    assert load_policy(tmp_path / "policy.pt").config.planner.dtype == "bfloat16"


def test_threads_option_sets_torch_threads():
    from octoolbox_cli.main import main

    old = torch.get_num_threads()
    try:
        result = CliRunner().invoke(main, ["--threads", "2", "report", "--help"])
        assert result.exit_code == 0, result.output
        assert torch.get_num_threads() == 2
        result = CliRunner().invoke(main, ["--threads", "0", "report", "--help"])
        assert result.exit_code == 2 and "0 is not in the range x>=1" in result.output
    finally:
        torch.set_num_threads(old)


def test_imitate_lists_at_most_15_options():
    """Issue 24's limit: the options every run needs; the rest is `--set SECTION.FIELD=VALUE`."""
    import click

    context = click.Context(imitate)
    options = [p for p in imitate.get_params(context) if isinstance(p, click.Option)]
    shown = [" ".join(p.opts) for p in options if not p.hidden]
    assert any("--help" in o for o in shown) and "--set" in shown and len(shown) <= 15, shown
