"""PI-Net's planner precision chosen at test time (``octool evaluate --planner-dtype``).

A run trained in bfloat16 on a CPU with AMX is evaluated on CPUs without it, where
bfloat16 is emulated and over ten times slower than float32 (docs/benchmarks.md);
the override must change the planner's arithmetic and nothing else.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from octoolbox_cli.main import main
from octoolbox_learn.experiments.sources import run_source
from octoolbox_learn.policies.pinet import bfloat16_is_native, emulated_bfloat16_warning

RUNS = Path(__file__).parent.parent.parent / "results" / "reproduction" / "runs"
PINET = RUNS / "swingup-pinet"  # trained in float32 (its config.json has the default)

# /proc/cpuinfo flags, abridged, of this project's machines
SAPPHIRE_RAPIDS = "fpu sse avx2 avx512f avx512_bf16 amx_bf16 amx_tile amx_int8"
EPYC_AVX2 = "fpu sse sse2 avx avx2 fma bmi2 sha_ni"


def test_native_bfloat16_is_read_from_the_cpu_flags():
    assert bfloat16_is_native(SAPPHIRE_RAPIDS) is True
    assert bfloat16_is_native("avx512f avx512_bf16") is True
    assert bfloat16_is_native(EPYC_AVX2) is False
    assert bfloat16_is_native("") is None  # flags unknown (another system): no claim
    assert emulated_bfloat16_warning("bfloat16", EPYC_AVX2, compiled=False).startswith("warning:")
    assert emulated_bfloat16_warning("bfloat16", SAPPHIRE_RAPIDS, compiled=False) is None
    assert emulated_bfloat16_warning("float32", EPYC_AVX2, compiled=False) is None
    # the compiled kernels emulate bfloat16 at float32's speed: nothing to warn about
    assert emulated_bfloat16_warning("bfloat16", EPYC_AVX2, compiled=True) is None


def test_the_warning_asks_whether_the_kernels_run(monkeypatch):
    from octoolbox_learn.policies import pinet

    monkeypatch.setattr(pinet, "bfloat16_is_native", lambda flags=None: False)
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")  # the kernels are not taken
    assert pinet.emulated_bfloat16_warning("bfloat16", EPYC_AVX2).startswith("warning:")


def _first_controls(rollout_dtype):
    task, make, source = run_source(PINET, samples=64, rollout_dtype=rollout_dtype)
    controller = make(4)
    controller.reset(7)
    X = np.random.default_rng(0).normal(size=(4, controller.policy.spec.nx))
    return controller(X), controller, source


@pytest.mark.skipif(not (PINET / "policy.pt").exists(), reason="no committed PI-Net run")
def test_rollout_dtype_override_changes_only_the_planners_arithmetic():
    own, own_ctrl, own_source = _first_controls(None)
    f32, f32_ctrl, f32_source = _first_controls("float32")
    bf16, bf16_ctrl, bf16_source = _first_controls("bfloat16")
    assert own_ctrl.policy.config.planner.dtype == "float32"
    assert bf16_ctrl.policy.config.planner.dtype == "bfloat16"
    # the run's own precision is float32: the explicit float32 is the same planner, bit for bit
    np.testing.assert_array_equal(f32, own)
    assert "rollout_dtype" not in own_source  # earlier evaluation files keep their header
    assert f32_source["rollout_dtype"] == "float32" and bf16_source["rollout_dtype"] == "bfloat16"
    # bfloat16 rounds the rollout (8 bits of mantissa): a different plan, near float32's
    assert not np.array_equal(bf16, f32)
    u_range = np.asarray(bf16_ctrl.policy.spec.u_max) - np.asarray(bf16_ctrl.policy.spec.u_min)
    assert np.max(np.abs(bf16 - f32) / u_range) < 0.05


def test_rollout_dtype_is_refused_for_a_policy_without_a_planner():
    fnn = RUNS / "swingup-fnn"
    if not (fnn / "policy.pt").exists():
        pytest.skip("no committed FNN run")
    result = CliRunner().invoke(main, ["evaluate", str(fnn), "--planner-dtype", "float32"])
    assert result.exit_code == 2
    assert "planning policy (PI-Net) only" in result.output and "'fnn'" in result.output
    bad = CliRunner().invoke(main, ["evaluate", str(PINET), "--planner-dtype", "float16"])
    assert bad.exit_code == 2 and "'float16' is not one of" in bad.output
    with pytest.raises(ValueError, match="'float64' is not allowed; allowed: float32, bfloat16"):
        run_source(PINET, rollout_dtype="float64")


def test_an_evaluation_at_its_own_test_setting_keeps_the_runs_own_file(tmp_path):
    import shutil

    from octoolbox_cli.evaluate import setting_dirname

    assert setting_dirname(None, None, None) == ""
    assert setting_dirname(2000, 2, None) == "test-K2000-U2"
    assert setting_dirname(None, 2, "float32") == "test-U2-float32"
    run = tmp_path / "run"
    run.mkdir()
    for name in ("config.json", "policy.pt"):
        shutil.copy(PINET / name, run / name)
    result = CliRunner().invoke(main, ["evaluate", str(run), "--K", "4", "--U", "1", "--trials",
                                       "1", "--perturb", "baseline", "--quiet"])
    assert result.exit_code == 0, result.output
    assert not (run / "evaluation.json").exists()
    saved = json.loads((run / "test-K4-U1" / "evaluation.json").read_text())
    assert (saved["source"]["K"], saved["source"]["U"], saved["trials"]) == (4, 1, 1)


def test_evaluate_device_is_checked_before_anything_runs():
    import torch

    from octoolbox_cli.evaluate import setting_dirname

    assert setting_dirname(2000, 2, None, "cuda") == "test-K2000-U2-cuda"
    assert "device" not in run_source(PINET, device="cpu")[2]  # the default, recorded as such
    with pytest.raises(ValueError, match="device 'tpu' is not allowed; allowed: cpu, cuda"):
        run_source(PINET, device="tpu")
    expert = CliRunner().invoke(main, ["evaluate", "--expert", "--plant", "cartpole",
                                       "--device", "cuda"])
    assert expert.exit_code == 2 and "the experts run on the CPU" in expert.output
    if not torch.cuda.is_available():
        result = CliRunner().invoke(main, ["evaluate", str(PINET), "--device", "cuda"])
        assert result.exit_code == 2
        assert "no CUDA device is available to torch" in result.output
