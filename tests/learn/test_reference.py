"""The previewed reference in the policies' inputs (``PolicyConfig.reference_preview``).

Truths: a quadcopter state placed on its reference (position and velocity from the curve
at the same time) has zero relative position and velocity in the observation, and an
offset state has minus its offset there; the policy a controller runs gets exactly those
observations; data collected from offset starts carry minus the offset at their first step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from octoolbox.protocol.observations import reference_observation
from octoolbox.protocol.tasks import make_task
from octoolbox_learn.config import resolve
from octoolbox_learn.controllers import PolicyController, policy_inputs
from octoolbox_learn.dagger import collect, spec_for
from octoolbox_learn.experts import make_expert
from octoolbox_learn.policies import build_policy, load_policy

CIRCLE = make_task("quad", "circle")


def on_curve(task, times):
    """States on ``task``'s reference at ``times``: position and velocity of the curve."""
    X = np.zeros((len(times), 12))
    X[:, 0:3] = task.curve.position(times)
    X[:, 6:9] = task.curve.velocity(times)
    return X


def test_observation_of_states_on_and_off_the_reference():
    times = np.array([0.0, 2.5, 7.1])
    X = on_curve(CIRCLE, times)
    obs = reference_observation(X, times, CIRCLE.reference_fn, 2, CIRCLE.dt)
    assert obs.shape == (3, 12 + 2 * 16)
    np.testing.assert_array_equal(obs[:, :12], X)
    row0 = obs[:, 12:28]
    np.testing.assert_allclose(row0[:, 0:3], 0.0, atol=1e-12)  # on the reference
    np.testing.assert_allclose(row0[:, 6:9], 0.0, atol=1e-12)
    # feed-forward thrusts: hover plus the centripetal acceleration w^2 r of the 1 m circle
    w = 2 * np.pi / 15
    np.testing.assert_allclose(row0[:, 12:], np.hypot(9.81, w**2) / 4, rtol=1e-9)
    # the second row: one step ahead along the curve
    ahead = CIRCLE.curve.position(times + CIRCLE.dt) - X[:, 0:3]
    np.testing.assert_allclose(obs[:, 28:31], ahead, atol=1e-12)
    offset = np.array([0.3, -0.2, 0.1])
    moved = X.copy()
    moved[:, 0:3] += offset
    shifted = reference_observation(moved, times, CIRCLE.reference_fn, 1, CIRCLE.dt)
    np.testing.assert_allclose(shifted[:, 12:15], -np.tile(offset, (3, 1)), atol=1e-12)
    with pytest.raises(ValueError, match=r"times must have shape \(3,\)"):
        reference_observation(X, times[:2], CIRCLE.reference_fn, 1, CIRCLE.dt)
    with pytest.raises(ValueError, match="preview must be an integer >= 0; got -1"):
        reference_observation(X, times, CIRCLE.reference_fn, -1, CIRCLE.dt)


def test_controller_feeds_the_policy_the_observation():
    config = resolve("quad", "circle", "mpc-fnn", overrides={"policy.reference_preview": 1})
    spec = spec_for(config, CIRCLE)
    assert (spec.nx, spec.n_reference, spec.n_inputs, spec.n_features) == (12, 16, 28, 28)
    policy = build_policy(spec, config.policy, seed=0)
    times = np.array([1.0, 6.0])
    X = on_curve(CIRCLE, np.array([1.0, 1.0]))  # the same state twice, at two times
    u = PolicyController(policy, task=CIRCLE)(X, times)
    assert not np.allclose(u[0], u[1])  # the reference, not the state, differs
    obs = torch.as_tensor(reference_observation(X, times, CIRCLE.reference_fn, 1, CIRCLE.dt),
                          dtype=torch.float32)
    with torch.no_grad():
        expected = policy(obs, policy.initial_sequence(2))[:, 0].clamp(0.0, 4.905).numpy()
    np.testing.assert_allclose(u, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="reads 1 row\\(s\\) of the task's reference"):
        PolicyController(policy)
    with pytest.raises(ValueError, match="pass the time t of each state"):
        policy_inputs(policy, CIRCLE, X, None)
    # the checkpoint keeps the wider input
    again = load_policy(policy.checkpoint())
    assert again.spec.n_reference == 16 and again.config.reference_preview == 1


def test_collected_inputs_carry_the_reference_relative_to_the_state():
    config = resolve("quad", "circle", "fnn", "smoke", algo="dagger",
                     overrides={"policy.reference_preview": 1})
    task = dataclasses.replace(CIRCLE, train_steps=5)
    learner = PolicyController(build_policy(spec_for(config, task), config.policy, seed=0),
                               task=task)
    expert = make_expert(task, config.expert, 4)
    data, _ = collect(task, expert, learner, 1.0, 4, 0, 0, x0_offset=0.3, x0_axes="xy")
    assert data.states.shape == (4, 5, 28)
    X, rel = data.states[:, 0, :12], data.states[:, 0, 12:15]
    X0, t0 = task.sample_initial_states(4, np.random.default_rng(
        np.random.SeedSequence([0, 0]).spawn(6)[0]))
    offsets = X[:, 0:3] - X0[:, 0:3]
    assert np.abs(offsets[:, 2]).max() == 0 and np.abs(offsets[:, :2]).max() > 0
    np.testing.assert_allclose(rel, -offsets, atol=1e-5)  # float32 records
    later = data.states[:, 3]
    times = t0 + 3 * task.dt
    np.testing.assert_allclose(later, reference_observation(
        later[:, :12].astype(float), times, task.reference_fn, 1, task.dt), atol=1e-5)


def test_reference_preview_is_refused_without_a_reference():
    with pytest.raises(ValueError, match="task 'swingup' has nr = 0"):
        resolve("cartpole", "swingup", "fnn", overrides={"policy.reference_preview": 1})
    assert resolve("quad", "fig8", "pinet").policy.reference_preview == 0  # the protocol's


def test_policy_inputs_are_the_environments_observation():
    from octoolbox.envs.episodes import EpisodeBatch, task_spec

    config = resolve("quad", "fig8", "fnn", overrides={"policy.reference_preview": 2})
    policy = build_policy(spec_for(config, make_task("quad", "fig8")), config.policy, seed=0)
    task = make_task("quad", "fig8")
    batch = EpisodeBatch(task_spec(task, preview=2), 3, vectorized=True)
    batch.start([0, 1, 2], [np.random.default_rng(i) for i in range(3)])
    batch.step(np.full((3, 4), 2.6), [np.random.default_rng(9)] * 3, np.ones(3, bool))
    np.testing.assert_array_equal(policy_inputs(policy, task, batch.X, batch.times),
                                  batch.observe())
