"""``octool imitate``: usage errors and a refused resume."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner

from cli.imitate import imitate


@pytest.mark.parametrize("args, message", [
    (["--policy", "fnn", "--algo", "mpc-dagger"], "'mpc-dagger' trains sequence policies"),
    (["--policy", "mpc-fnn", "--algo", "dagger"], "'dagger' trains reactive"),
    (["--policy", "fnn", "--samples", "10"], "applies to --policy pinet only"),
    (["--policy", "mpc-rnn", "--rollout-dtype", "bfloat16"], "--rollout-dtype applies to"),
    (["--policy", "pinet", "--rollout-dtype", "float16"], "Invalid value for '--rollout-dtype'"),
    (["--policy", "fnn", "--plant", "quad", "--task", "swingup"], "not a task of 'quad'"),
    (["--policy", "cnn"], "Invalid value for '--policy'"),
    (["--policy", "fnn", "--collect-noise", "-1"], "-1.0 is not in the range x>=0"),
    (["--policy", "fnn", "--planner-noise", "0.3"], "--planner-noise applies to --policy pinet"),
    (["--policy", "pinet", "--planner-noise", "0"], "0.0 is not in the range x>0"),
    (["--policy", "fnn", "--collect-x0-offset", "-0.5"], "-0.5 is not in the range x>=0"),
    (["--policy", "fnn", "--collect-x0-offset", "0.5"], "'cartpole' task 'swingup' has none"),
    (["--policy", "fnn", "--plant", "quad", "--collect-x0-axes", "z"], "moves nothing without"),
    (["--policy", "fnn", "--plant", "quad", "--collect-x0-axes", "x"],
     "Invalid value for '--collect-x0-axes'"),
    (["--policy", "fnn", "--planner-temperature", "0.1"], "--planner-temperature applies to"),
    (["--policy", "fnn", "--planner-iterations", "2"], "--planner-iterations applies to"),
    (["--policy", "pinet", "--planner-iterations", "0"], "0 is not in the range x>=1"),
    (["--policy", "mpc-fnn", "--planner-antithetic"], "--planner-antithetic applies to"),
    (["--policy", "pinet", "--planner-antithetic", "--samples", "9"], "even number of samples"),
    (["--policy", "fnn", "--planner-cost-init", "zero"], "--planner-cost-init applies to"),
    (["--policy", "pinet", "--planner-noise-knots", "0,x"], "not a comma-separated list"),
    (["--policy", "pinet", "--planner-noise-knots", "0,5"], "must end at the last step H - 1"),
    (["--policy", "fnn", "--sequence-noise", "0.3"], "--sequence-noise applies to the MPC-type"),
    (["--policy", "rnn", "--first-control-weight", "10"], "--first-control-weight applies to"),
    (["--policy", "mpc-rnn", "--first-control-weight", "0"], "0.0 is not in the range x>0"),
    (["--policy", "fnn", "--reference-preview", "1"], "task 'swingup' has nr = 0"),
    (["--policy", "fnn", "--plant", "quad", "--reference-preview", "-1"],
     "-1 is not in the range x>=0"),
    (["--policy", "mpc-rnn", "--expert-reference", "path"], "(--expert-reference path)"),
    (["--policy", "mpc-rnn", "--plant", "quad", "--expert-reference", "nearest"],
     "Invalid value for '--expert-reference'"),
])
def test_usage_errors(tmp_path, args, message):
    result = CliRunner().invoke(imitate, [*args, "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    assert message in result.output


def test_resume_with_a_different_config_is_refused(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    from learn.presets import resolve

    saved = resolve("cartpole", "swingup", "fnn", "dagger", "quick").to_dict()
    (out / "config.json").write_text(json.dumps(saved))
    result = CliRunner().invoke(
        imitate, ["--policy", "fnn", "--epochs", "7", "--out", str(out), "--resume", "--quiet"]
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
    from learn.presets import resolve

    out = tmp_path / "r"
    printed = resolved("--policy", "fnn", "--epochs", "7", "--seed", "3", "--out", str(out))
    assert not out.exists()
    # what a run writes to config.json: the preset with the two options applied
    expected = resolve("cartpole", "swingup", "fnn", "dagger", "quick", epochs=7, seed=3)
    assert printed == json.loads(json.dumps(expected.to_dict()))
    assert printed["train"]["epochs"] == 7 and printed["seed"] == 3
    assert resolved("--policy", "fnn") == resolved("--policy", "fnn", "--seed", "0")  # no --out
    result = CliRunner().invoke(imitate, ["--policy", "fnn"])
    assert result.exit_code == 2 and "Missing option '--out'" in result.output


def test_collect_noise_option_reaches_the_run_config():
    quick = resolved("--plant", "quad", "--task", "circle", "--policy", "fnn")["dagger"]
    assert quick["collect_noise_std"] == 0.5  # the quick preset's, on the quadcopter
    dagger = resolved("--plant", "quad", "--task", "circle", "--policy", "fnn",
                      "--collect-noise", "0")["dagger"]
    assert dagger["collect_noise_std"] == 0.0 and dagger["state_bound"] == 20.0


def test_rollout_dtype_option_reaches_the_policy(tmp_path):
    from learn.dagger import RunConfig, spec_for
    from learn.policies import build_policy, load_policy
    from octoolbox.tasks import make_task

    printed = resolved("--policy", "pinet", "--rollout-dtype", "bfloat16")
    assert printed["policy"]["rollout_dtype"] == "bfloat16"
    assert resolved("--policy", "pinet")["policy"]["rollout_dtype"] == "float32"
    # the policy built from that configuration runs, and saves, its rollout in bfloat16
    config = RunConfig.from_dict(printed)
    policy = build_policy(spec_for(config, make_task("cartpole")), config.policy, seed=0)
    torch.save(policy.checkpoint(), tmp_path / "policy.pt")
    assert load_policy(tmp_path / "policy.pt").config.rollout_dtype == "bfloat16"


def test_threads_option_sets_torch_threads():
    from cli.main import main

    old = torch.get_num_threads()
    try:
        result = CliRunner().invoke(main, ["--threads", "2", "report", "--help"])
        assert result.exit_code == 0, result.output
        assert torch.get_num_threads() == 2
        result = CliRunner().invoke(main, ["--threads", "0", "report", "--help"])
        assert result.exit_code == 2 and "0 is not in the range x>=1" in result.output
    finally:
        torch.set_num_threads(old)
