"""Normalizer scale floors and the truncation of learner episodes that leave the data's range."""

import numpy as np
import pytest

from octoolbox_learn.dagger import DaggerConfig, in_bounds
from octoolbox_learn.datasets import Dataset
from octoolbox_learn.policies.base import Normalizer


def _data(rng):
    states = np.column_stack([rng.normal(0, 2.0, 500), rng.normal(1.0, 1e-6, 500),
                              rng.normal(0, 0.5, 500)])
    return states, rng.normal(0, 1, (500, 2))


def test_relative_floor_lifts_degenerate_scales_only():
    states, controls = _data(np.random.default_rng(0))
    plain, floored = Normalizer(3, 2), Normalizer(3, 2)
    plain.fit(states, controls)
    floored.fit(states, controls, relative_floor=0.1)
    std = states.std(0)
    np.testing.assert_allclose(plain.x_scale.numpy(), [std[0], 1e-3, std[2]], rtol=1e-6)
    np.testing.assert_allclose(floored.x_scale.numpy(), [std[0], 0.1 * std[0], std[2]],
                               rtol=1e-6)
    np.testing.assert_allclose(floored.x_mean.numpy(), states.mean(0), rtol=1e-6, atol=1e-7)


def test_in_bounds_flags_far_and_nonfinite_states():
    states, controls = _data(np.random.default_rng(1))
    norm = Normalizer(3, 2)
    norm.fit(states, controls, relative_floor=0.1)
    X = np.zeros((2, 4, 3))
    X[..., 1] = 1.0
    X[0, 2, 0] = 10 * states[:, 0].std()  # 10 scales out in feature 0
    X[1, 1, 2] = np.nan
    keep = in_bounds(norm, X, bound=5.0)
    assert keep.tolist() == [[True, True, False, True], [True, False, True, True]]
    assert in_bounds(norm, X, bound=20.0)[0].all()


def test_truncation_drops_every_step_after_the_first_excursion():
    E, T = 2, 5
    data = Dataset(np.ones((E, T, 3), np.float32), np.zeros((E, T, 2, 1), np.float32),
                   np.zeros((E, T, 2, 1), np.float32), np.ones((E, T), bool),
                   np.zeros(E, np.int32))
    keep = np.array([[True, True, False, True, True], [True] * T])
    cut = data.truncated(keep)
    assert cut.valid.tolist() == [[True, True, False, False, False], [True] * T]
    assert np.isnan(cut.states[0, 2:]).all() and np.isfinite(cut.states[0, :2]).all()
    assert cut.size == 7 and data.size == 10  # the original is unchanged
    with pytest.raises(ValueError, match=r"shape \(2, 5\)"):
        data.truncated(keep[:, :3])


@pytest.mark.parametrize("field,value", [("state_bound", -1.0), ("state_bound", float("inf")),
                                         ("normalizer_relative_floor", 1.5)])
def test_bad_bound_options_name_the_value(field, value):
    with pytest.raises(ValueError, match=field):
        DaggerConfig(algo="dagger", **{field: value})


def test_quick_preset_collects_quadcopter_data_with_noise_and_leaves_the_paper_preset_alone():
    from octoolbox_learn.config import resolve

    quad = resolve("quad", "fig8", "mpc-rnn", "quick").dagger
    assert (quad.collect_noise_std, quad.normalizer_relative_floor, quad.state_bound) == (
        0.5, 0.1, 20.0)
    for plant, task, preset in (("cartpole", "swingup", "quick"), ("quad", "circle", "paper")):
        d = resolve(plant, task, "fnn", preset).dagger
        assert (d.collect_noise_std, d.normalizer_relative_floor, d.state_bound) == (0.0, 0.0, None)
