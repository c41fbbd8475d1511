"""Perturbation and sweep parsing; seeded, batched protocol evaluation."""

import numpy as np
import pytest

from octoolbox import CartPole, Quadcopter
from octoolbox.controllers.base import BatchController
from octoolbox.protocol.evaluation import evaluate, summarize, trial_initial_states
from octoolbox.protocol.perturbations import (
    parse_perturbation,
    parse_perturbations,
    parse_sweep,
)
from octoolbox.protocol.tasks import make_task


def test_protocol_perturbations_parse_to_their_meanings():
    quad, cart = Quadcopter(), CartPole()
    assert parse_perturbation("baseline", quad).params == {}
    assert parse_perturbation("sigma+0.9", quad).noise_std == 0.9
    assert parse_perturbation("x0+0.5", quad).x0_offset == 0.5
    assert parse_perturbation("l/2", quad).params == {"arm_length": 0.125}
    assert parse_perturbation("m+0.3", quad).params == {"mass": pytest.approx(1.3)}
    assert parse_perturbation("M+0.2", cart).params == {"cart_mass": pytest.approx(1.2)}
    assert parse_perturbation("l+0.2", cart).params == {"pole_length": pytest.approx(0.7)}
    assert parse_perturbation("mass=1.25", quad).params == {"mass": 1.25}
    for task in (make_task("quad", "circle"), make_task("cartpole")):
        specs = task.protocol_perturbations
        for target in (task, task.plant):  # a plant stands for its default task
            labels = [p.label for p in parse_perturbations(",".join(specs), target)]
            assert labels == list(specs)
    assert parse_perturbation("x0+0.5", make_task("quad", "fig8")).positions == (0, 1, 2)
    assert parse_perturbation("l+0.2", cart).apply(cart).params.pole_length == pytest.approx(0.7)


@pytest.mark.parametrize(
    "spec, plant, words",
    [
        ("mass=abc", Quadcopter(), ["mass=abc", "not a number", "arm_length"]),
        ("wingspan=2", Quadcopter(), ["wingspan", "mass", "arm_length"]),
        ("M+0.2", Quadcopter(), ["M", "quadcopter", "m+0.3"]),
        ("x0+0.5", CartPole(), ["x0", "cartpole", "M+0.2", "l+0.2"]),
        ("m+-2", Quadcopter(), ["mass", "> 0"]),
        ("wobble", CartPole(), ["wobble", "baseline", "sigma+0.9"]),
    ],
)
def test_bad_perturbations_list_what_is_allowed(spec, plant, words):
    with pytest.raises(ValueError) as info:
        parse_perturbation(spec, plant)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_sweeps():
    name, values = parse_sweep("mass=1.0:1.5:0.05", Quadcopter())
    assert name == "mass" and values.size == 11
    np.testing.assert_allclose(values[[0, -1]], [1.0, 1.5])
    name, values = parse_sweep("pole_length=0.3:0.8:0.05", CartPole())
    assert name == "pole_length" and values.size == 11
    for bad, words in [("mass=a:b:c", ["NAME=START:STOP:STEP"]),
                       ("span=1:2:0.5", ["span", "mass"]),
                       ("mass=1.5:1.0:0.1", ["STOP >= START"]),
                       ("mass=-1:1:0.5", ["mass", "> 0"])]:
        with pytest.raises(ValueError) as info:
            parse_sweep(bad, Quadcopter())
        for w in words:
            assert w in str(info.value)


def test_x0_offsets_lie_on_the_sphere_and_are_seeded():
    task = make_task("quad")
    pert = parse_perturbation("x0+0.5", task.plant)
    X0, t0 = trial_initial_states(task, 64, seed=3, perturbation=pert)
    base, t0b = trial_initial_states(task, 64, seed=3)
    np.testing.assert_allclose(np.linalg.norm(X0[:, :3] - base[:, :3], axis=1), 0.5)
    np.testing.assert_array_equal(t0, t0b)
    again, _ = trial_initial_states(task, 64, seed=3, perturbation=pert)
    np.testing.assert_array_equal(X0, again)


def test_summarize_counts_only_successes_in_cost():
    cell = summarize("x", [1.0, 3.0, 150.0, np.inf], threshold=100)
    assert cell.success_rate == 0.5 and cell.successes == 2 and cell.success_percent == 50.0
    assert cell.cost_mean == 2.0 and cell.cost_std == 1.0
    none = summarize("y", [np.inf, 200.0], threshold=100)
    assert none.success_rate == 0 and np.isnan(none.cost_mean)
    assert none.as_dict()["cost_mean"] is None


class Damping(BatchController):
    """A batch controller that pushes the cart-pole's cart towards 0 (not a swing-up)."""
    def reset(self, seeds=None):
        self.seeds = seeds

    def __call__(self, X, t):
        return -(2.0 * X[:, 0:1] + 1.0 * X[:, 2:3])


def test_evaluate_is_reproducible_and_uses_the_perturbed_plant():
    task = make_task("cartpole")
    a = evaluate(task, Damping(), parse_perturbation("sigma+0.9", task.plant), trials=8, seed=1)
    b = evaluate(task, Damping(), parse_perturbation("sigma+0.9", task.plant), trials=8, seed=1)
    assert a.costs == b.costs and a.trials == 8
    c = evaluate(task, Damping(), parse_perturbation("baseline", task.plant), trials=8, seed=1)
    assert a.costs != c.costs  # noise changes the outcome
    # per-trial controllers from a factory give the same result as the batch controller
    d = evaluate(task, lambda i: _single(Damping()), None, trials=8, seed=1)
    np.testing.assert_allclose(d.costs, c.costs, rtol=1e-9)


def _single(batch):
    class Single:
        def reset(self, seed=None):
            pass

        def __call__(self, x, t):
            return batch(x[None], np.array([t]))[0]

    return Single()


def test_offset_diagnostics_keep_the_sphere_draws_and_restrict_the_direction():
    """x0+R: |offset| = R in 3-D; x0xy+R: the same draws' horizontal part at length R (z
    untouched); x0z+R: +-R along z; the sphere's offsets are those of the former code (normalized
    standard normal draws of the [seed, 1] stream), so Table 1's x0+0.5 cells are unchanged."""
    task = make_task("quad", "circle")
    X0, _ = trial_initial_states(task, 64, 3)
    sphere, _ = trial_initial_states(task, 64, 3, parse_perturbation("x0+0.5", task.plant))
    flat, _ = trial_initial_states(task, 64, 3, parse_perturbation("x0xy+0.5", task.plant))
    vert, _ = trial_initial_states(task, 64, 3, parse_perturbation("x0z+0.5", task.plant))
    draws = np.random.default_rng([3, 1]).standard_normal((64, 3))
    np.testing.assert_allclose(sphere[:, :3] - X0[:, :3],
                               0.5 * draws / np.linalg.norm(draws, axis=1, keepdims=True))
    for offsets, axes in ((flat[:, :3] - X0[:, :3], [0, 1]), (vert[:, :3] - X0[:, :3], [2])):
        np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 0.5)
        other = [i for i in range(3) if i not in axes]
        np.testing.assert_array_equal(offsets[:, other], 0.0)
    assert np.sign(vert[:, 2] - X0[:, 2]).tolist() == np.sign(draws[:, 2]).tolist()
    np.testing.assert_array_equal(flat[:, 3:], X0[:, 3:])


def test_offsets_inside_the_ball_are_uniform_in_volume():
    """Uniform in the ball of radius R: P(|d| <= r) = (r / R)^3, so the median is R / 2^(1/3)."""
    from octoolbox.protocol.evaluation import position_offsets

    d = position_offsets(20000, 0.5, np.random.default_rng(0), inside=True)
    r = np.linalg.norm(d, axis=1)
    assert r.max() <= 0.5
    assert np.median(r) == pytest.approx(0.5 / 2 ** (1 / 3), rel=0.02)
    assert np.abs(d.mean(0)).max() < 0.01  # no preferred direction


def test_evaluate_reports_progress_once_per_simulated_step():
    # octool evaluate's progress bar is this callback (it stood still when it was not passed on)
    task = make_task("cartpole")
    calls = []
    evaluate(task, Damping(), None, trials=4, seed=0, steps=7, progress=calls.append)
    assert calls == [1] * 7
