"""Gymnasium environments: API conformance, vector = single, rewards = protocol costs, errors."""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from octoolbox import Plant  # noqa: E402
from octoolbox.envs import ENV_IDS, PlantEnv, PlantVectorEnv  # noqa: E402
from octoolbox.model.costs import QuadraticCost  # noqa: E402
from octoolbox.plants import CartPole  # noqa: E402

CART, CIRCLE, FIG8 = "octoolbox/CartPoleSwingUp-v0", "octoolbox/QuadcopterCircle-v0", \
    "octoolbox/QuadcopterFigure8-v0"
# check_env's two style recommendations that physical units contradict on purpose:
# actions are inputs in N (not [-1, 1]); reference entries of observations are unbounded.
RECOMMENDATIONS = (".*symmetric and normalized", ".*infinity")


def pendulum_plant() -> Plant:
    """A user's plant (examples/03): damped pendulum, theta = 0 hanging down."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 4)
    m, length, c, g = p[0], p[1], p[2], p[3]
    return Plant.from_expressions(
        x=x, u=u, p=p,
        xdot=ca.vertcat(x[1], -(g / length) * ca.sin(x[0]) - c * x[1] + u[0] / (m * length**2)),
        params={"mass": 0.5, "length": 0.4, "damping": 0.1, "gravity": 9.81},
        param_names=["mass", "length", "damping", "gravity"],
        state_names=["theta", "omega"], state_units=["rad", "rad/s"],
        input_names=["torque"], input_units=["N m"], u_min=[-3.0], u_max=[3.0], name="pendulum",
    )


PEND_Q, PEND_R, UPRIGHT = np.array([10.0, 1.0]), np.array([0.1]), np.array([np.pi, 0.0])


def pendulum_env(**kwargs) -> PlantEnv:
    cost = QuadraticCost(PEND_Q, PEND_R, x_ref=UPRIGHT)
    return PlantEnv(pendulum_plant(), cost, dt=0.05, steps=60, x0=[0.3, 0.0], **kwargs)


def strict_check(env) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for message in RECOMMENDATIONS:
            warnings.filterwarnings("ignore", message=message)
        check_env(env)


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_registered_envs_pass_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    strict_check(env.unwrapped)
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0  # something is drawn


def test_user_plant_env_passes_check_env_and_renders_its_plot():
    if "test/Pendulum-v0" not in gym.registry:  # registered, as a user would, for env.spec
        gym.register("test/Pendulum-v0", entry_point=pendulum_env)
    env = gym.make("test/Pendulum-v0", render_mode="rgb_array")
    strict_check(env.unwrapped)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([1.0]))
    frame = env.render()
    assert frame.shape[2] == 3 and frame.std() > 0


def test_spaces_are_physical_units():
    env = gym.make(CIRCLE).unwrapped
    np.testing.assert_array_equal(env.action_space.low, np.zeros(4))
    np.testing.assert_array_equal(env.action_space.high, np.full(4, 4.905))
    assert env.observation_space.shape == (12 + 10 * 16,)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs[:12], env.state)
    # the first previewed row is the reference now, relative to the state
    t0 = env._batch.t0[0]
    ref = env.episodes.reference_fn(np.array([t0, t0 + 0.02]))
    np.testing.assert_allclose(obs[12:24], ref[0, :12] - env.state)
    np.testing.assert_allclose(obs[24:28], ref[0, 12:])  # feed-forward thrust as it is
    np.testing.assert_allclose(obs[28:40], ref[1, :12] - env.state)


def _sync_and_vector(env_id, n, **kwargs):
    sync = gym.make_vec(env_id, n, vectorization_mode="sync", **kwargs)
    vector = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(vector, PlantVectorEnv)
    return sync, vector


def _assert_same_run(sync, vector, actions, seed):
    a, _ = sync.reset(seed=seed)
    b, _ = vector.reset(seed=seed)
    np.testing.assert_array_equal(a, b)
    ends = 0
    for act in actions:
        ra, rb = sync.step(act), vector.step(act)
        # CasADi (single) and lowered numpy (vector) round sin/cos alike to the last bit here
        np.testing.assert_allclose(rb[0], ra[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rb[1], ra[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(rb[2], ra[2])
        np.testing.assert_array_equal(rb[3], ra[3])
        ends += int(np.sum(ra[2] | ra[3]))
    return ends


def test_vector_env_equals_single_envs_with_autoreset_noise_and_params():
    # two cart-pole episodes (100 steps) and the autoreset between them, with noise and a
    # perturbed pole, from the constructor (applies to every episode of both)
    sync, vector = _sync_and_vector(CART, 3, noise_std=0.9, params={"pole_length": 0.7})
    actions = np.random.default_rng(1).uniform(-20, 20, (205, 3, 1))
    assert _assert_same_run(sync, vector, actions, seed=11) == 6  # every copy truncated twice


def test_vector_env_equals_single_envs_on_the_quadcopter():
    sync, vector = _sync_and_vector(FIG8, 2, steps=120)
    hover = 9.81 / 4
    actions = hover * (1 + 0.2 * np.random.default_rng(2).standard_normal((125, 2, 4)))
    assert _assert_same_run(sync, vector, actions, seed=5) == 2


def test_default_vectorization_is_the_vector_env():
    assert isinstance(gym.make_vec(CART, 2), PlantVectorEnv)


def _run_episode(env, actions, seed, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    states, rewards = [env.unwrapped.state], []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        states.append(env.unwrapped.state)
        rewards.append(r)
        if terminated or truncated:
            break
    return np.array(states), np.array(rewards), truncated


def test_swingup_return_is_minus_the_protocol_cost():
    env = gym.make(CART)
    actions = np.random.default_rng(0).uniform(-20, 20, (100, 1))
    X, rewards, truncated = _run_episode(env, actions, seed=4)
    assert truncated and X.shape == (101, 4)
    # protocol: second half of the episode (states 51..100), distance of (x, wrapped theta)
    expected = sum(math.hypot(x, math.atan2(math.sin(th), math.cos(th))) for x, th in X[51:, :2])
    assert np.all(rewards[:50] == 0)
    np.testing.assert_allclose(-rewards.sum(), expected, rtol=1e-12)


@pytest.mark.parametrize("env_id", [CIRCLE, FIG8])
def test_tracking_return_is_minus_the_protocol_cost(env_id):
    env = gym.make(env_id, steps=80)
    hover = 9.81 / 4
    actions = hover * (1 + 0.3 * np.random.default_rng(0).standard_normal((80, 4)))
    X, rewards, truncated = _run_episode(env, actions, seed=2)
    assert truncated
    # brute force over the protocol's curve (size 1 m, height 1 m): the nearest of 20000
    # points, then of 2000 points within one spacing of it (error below 2e-7 m)
    def curve(s):
        if env_id == CIRCLE:
            return np.stack([np.cos(s), np.sin(s), np.ones_like(s)], -1)
        return np.stack([np.sin(s), np.sin(s) * np.cos(s), np.ones_like(s)], -1)

    P = X[1:, None, :3]
    s = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    best = s[np.argmin(((P - curve(s)[None]) ** 2).sum(-1), axis=1)]
    fine = best[:, None] + np.linspace(-1, 1, 2001)[None, :] * (2 * np.pi / 20000)
    d = np.sqrt(((P - curve(fine)) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(-rewards, d, atol=1e-6)


def test_cost_env_return_is_minus_the_total_cost():
    env = pendulum_env()
    actions = np.random.default_rng(3).uniform(-3, 3, (60, 1))
    X, rewards, truncated = _run_episode(env, actions, seed=0)
    assert truncated and len(rewards) == 60
    dx = X - UPRIGHT
    J = 0.5 * np.sum(dx[:-1] ** 2 * PEND_Q) + 0.5 * np.sum(actions**2 * PEND_R)
    J += 0.5 * np.sum(dx[-1] ** 2 * PEND_Q)
    np.testing.assert_allclose(-rewards.sum(), J, rtol=1e-10)


def test_observation_of_a_constant_reference_is_the_error():
    env = pendulum_env()
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, [0.3, 0.0, np.pi - 0.3, 0.0, 0.0])


def test_reset_params_change_the_simulated_plant_for_that_episode():
    env = gym.make(CART)
    obs, _ = env.reset(seed=0, options={"params": {"pole_length": 0.8, "cart_mass": 1.5}})
    nxt, *_ = env.step(np.array([30.0]))  # beyond the bound: clamped to 20 N
    truth = CartPole().with_params(pole_length=0.8, cart_mass=1.5).discretize(0.05)
    np.testing.assert_allclose(nxt, truth.step(obs, [20.0]), rtol=1e-12)
    obs, _ = env.reset(seed=0)  # no options: nominal again
    nxt, *_ = env.step(np.array([5.0]))
    np.testing.assert_allclose(nxt, CartPole().discretize(0.05).step(obs, [5.0]), rtol=1e-12)


def test_reset_perturbation_spec_and_noise():
    env = gym.make(CIRCLE)
    base, _ = env.reset(seed=7)
    moved, _ = env.reset(seed=7, options={"perturbation": "x0+0.5"})
    np.testing.assert_allclose(np.linalg.norm(moved[:3] - base[:3]), 0.5)
    np.testing.assert_array_equal(moved[3:12], base[3:12])
    env.reset(seed=1, options={"noise_std": 0.2})
    hover = np.full(4, 2.0)
    applied = np.array([env.step(hover)[4]["input"] for _ in range(400)])
    noise = applied - hover
    assert abs(noise.std() - 0.2) < 0.02 and abs(noise.mean()) < 0.02


def test_vector_reset_takes_one_parameter_value_per_copy():
    envs = gym.make_vec(CART, 3)
    lengths = np.array([0.4, 0.6, 0.9])
    obs, _ = envs.reset(seed=0, options={"params": {"pole_length": lengths}})
    nxt, *_ = envs.step(np.full((3, 1), 7.0))
    for i, length in enumerate(lengths):
        model = CartPole().with_params(pole_length=length).discretize(0.05)
        np.testing.assert_allclose(nxt[i], model.step(obs[i], [7.0]), rtol=1e-12)


def test_divergence_terminates_with_the_divergence_cost():
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    blowup = Plant.from_expressions(x=x, u=u, xdot=x**2 + u, name="blowup")
    env = PlantEnv(blowup, QuadraticCost([1.0], [1.0]), dt=0.1, steps=100, x0=[5.0],
                   divergence_cost=123.0)
    obs, _ = env.reset(seed=0)
    terminated, steps = False, 0
    while not terminated and steps < 100:
        obs, r, terminated, truncated, info = env.step(np.zeros(1))
        steps += 1
    assert terminated and not truncated and info["diverged"] and steps < 10
    assert "x0" in info["diverged_reason"]
    assert r == -123.0 and np.all(np.isfinite(obs))


def test_truncated_exactly_at_the_episode_length():
    env = gym.make(CART, steps=7)
    env.reset(seed=0)
    flags = [env.step(np.zeros(1))[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        PlantEnv(task="cartpole/swingup").step(np.zeros(1))
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        PlantVectorEnv(2, task="cartpole/swingup").step(np.zeros((2, 1)))


def test_bad_input_gives_clear_errors():
    env = gym.make(CART)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown parameter 'pole_lenght'.*allowed:.*pole_length"):
        env.reset(options={"params": {"pole_lenght": 0.7}})
    with pytest.raises(ValueError, match=r"parameter 'pole_length' must be a finite number > 0"):
        env.reset(options={"params": {"pole_length": -1.0}})
    with pytest.raises(ValueError, match=r"unknown reset option 'noise'; allowed: params"):
        env.reset(options={"noise": 0.1})
    with pytest.raises(ValueError, match=r"perturbation 'x0\+0.5' for cartpole.*position_indices"):
        env.reset(options={"perturbation": "x0+0.5"})
    with pytest.raises(ValueError, match=r"action must have shape \(1,\).*force.*got shape \(2,\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"action must be finite"):
        env.step(np.array([np.nan]))
    envs = gym.make_vec(CART, 4)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(4, 1\).*got shape \(4,\)"):
        envs.step(np.zeros(4))
    with pytest.raises(ValueError, match=r"parameter 'pole_length': 2 values for 4 copies"):
        envs.reset(options={"params": {"pole_length": [0.5, 0.6]}})
    with pytest.raises(ValueError, match=r"needs plant, cost, dt, steps and x0; missing: dt"):
        PlantEnv(pendulum_plant(), QuadraticCost(PEND_Q, PEND_R), steps=10, x0=[0, 0])
    with pytest.raises(ValueError, match=r"unknown plant 'cartpol'"):
        PlantEnv(task="cartpol/swingup")


def test_environments_page_examples_run(tmp_path, monkeypatch):
    text = (Path(__file__).parent.parent.parent / "docs" / "environments.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 6
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, "docs/environments.md", "exec"), namespace)
        if i == 0:  # float32, [-1, 1]: 0.5 is 10 N of [-20, 20]
            assert namespace["obs"].dtype == np.float32
            np.testing.assert_allclose(namespace["info"]["input"], [10.0])
    assert namespace["expert"] > -5 and namespace["zero"] < -100  # the page's "about" values
    assert len(namespace["states"]) == 101
    assert namespace["obs"].shape == (2 + 1 * 3,)  # the pendulum: state, then r - x and u_ref
    assert namespace["frame"].shape[2] == 3
    assert "my/Pendulum-v0" in gym.registry


def test_module_prefixed_id_imports_the_package():
    env = gym.make("octoolbox.envs:octoolbox/CartPoleSwingUp-v0")
    assert isinstance(env.unwrapped, PlantEnv)


def test_vector_reset_options_hold_for_the_automatic_resets():
    envs = gym.make_vec(CART, 2, steps=3)
    envs.reset(seed=0, options={"params": {"pole_length": 0.8}})
    for _ in range(3):
        *_, truncated, _ = envs.step(np.zeros((2, 1)))
    assert truncated.all()
    obs, reward, *_ = envs.step(np.zeros((2, 1)))  # the automatic reset: reward 0
    assert np.all(reward == 0)
    nxt, *_ = envs.step(np.full((2, 1), 4.0))
    model = CartPole().with_params(pole_length=0.8).discretize(0.05)
    for i in range(2):
        np.testing.assert_allclose(nxt[i], model.step(obs[i], [4.0]), rtol=1e-12)


def test_leaving_the_plants_domain_terminates():
    # the quadcopter's domain: positions within 100 m (Plant.state_bound); with all rotors
    # off it falls 100 m in about 4.5 s, long before the 1e6 divergence limit
    env = gym.make(CIRCLE)
    env.reset(seed=0)
    terminated, steps = False, 0
    while not terminated and steps < 750:
        obs, r, terminated, truncated, info = env.step(np.zeros(4))
        steps += 1
    assert terminated and 200 < steps < 250 and r == -100.0
    assert "domain" in info["diverged_reason"] and abs(obs[2]) <= 100


def test_vector_env_renders_each_copy():
    envs = gym.make_vec(CART, 2, render_mode="rgb_array")
    envs.reset(seed=0)
    for _ in range(3):
        envs.step(np.array([[20.0], [-20.0]]))
    frames = envs.render()
    assert len(frames) == 2 and all(f.ndim == 3 and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # two carts in different places


# ------------------------------------------------------------------ RL users
def test_registered_specs_have_the_protocol_episode_length():
    # docs/protocol.md: cart-pole episodes of 5 s at 0.05 s, quadcopter test episodes of
    # 15 s (one lap) at 0.02 s
    lengths = {CART: 100, CIRCLE: 750, FIG8: 750}
    assert {i: gym.spec(i).max_episode_steps for i in ENV_IDS} == lengths
    env = gym.make(CART)
    assert env.spec.max_episode_steps == 100
    env.reset(seed=0)
    flags = [env.step(np.zeros(1))[3] for _ in range(100)]
    assert flags == [False] * 99 + [True]


def _rl_options():
    return {"dtype": np.float32, "normalize_actions": True}


@pytest.mark.parametrize("env_id", list(ENV_IDS))
@pytest.mark.parametrize("options", [_rl_options(), {"dtype": np.float32},
                                     {"normalize_actions": True}], ids=str)
def test_float32_and_normalized_actions_pass_check_env(env_id, options):
    env = gym.make(env_id, **options).unwrapped
    dtype = options.get("dtype", np.float64)
    assert env.observation_space.dtype == dtype and env.action_space.dtype == dtype
    if options.get("normalize_actions"):
        np.testing.assert_array_equal(env.action_space.low, -1)
        np.testing.assert_array_equal(env.action_space.high, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if not options.get("normalize_actions"):
            warnings.filterwarnings("ignore", message=RECOMMENDATIONS[0])
        warnings.filterwarnings("ignore", message=RECOMMENDATIONS[1])
        check_env(env)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == dtype


BOUNDS = {CART: (np.array([-20.0]), np.array([20.0])),
          CIRCLE: (np.zeros(4), np.full(4, 4.905))}


@pytest.mark.parametrize("env_id", [CART, CIRCLE])
@pytest.mark.parametrize("vector", [False, True], ids=["single", "vector"])
def test_normalized_float32_episode_is_the_physical_episode(env_id, vector):
    # actions a in [-1.2, 1.2] (beyond [-1, 1] the input is clamped) against the physical
    # inputs low + (a + 1) (high - low) / 2, with control noise from the same seed
    low, high = BOUNDS[env_id]
    n = 2
    kwargs = {"steps": 60, "noise_std": 0.5}
    if vector:
        rl = gym.make_vec(env_id, n, **_rl_options(), **kwargs)
        phys = gym.make_vec(env_id, n, **kwargs)
        shape = (n, low.size)
    else:
        rl, phys = gym.make(env_id, **_rl_options(), **kwargs), gym.make(env_id, **kwargs)
        shape = (low.size,)
    a = np.random.default_rng(4).uniform(-1.2, 1.2, (60, *shape)).astype(np.float32)
    obs_rl, _ = rl.reset(seed=3)
    obs_phys, _ = phys.reset(seed=3)
    assert obs_rl.dtype == np.float32 and obs_phys.dtype == np.float64
    np.testing.assert_array_equal(obs_rl, obs_phys.astype(np.float32))
    for k in range(60):
        u = low + (a[k].astype(np.float64) + 1) / 2 * (high - low)
        o1, r1, te1, tr1, _ = rl.step(a[k])
        o2, r2, te2, tr2, _ = phys.step(u)
        np.testing.assert_allclose(o1, o2, rtol=2e-6, atol=1e-5)
        np.testing.assert_allclose(r1, r2, rtol=1e-6, atol=1e-9)
        np.testing.assert_array_equal(te1, te2)
        np.testing.assert_array_equal(tr1, tr2)
    assert np.all(tr1)  # the whole episode was compared


def test_vector_env_truncates_at_max_episode_steps_as_time_limit_does():
    sync, vector = _sync_and_vector(CART, 2, max_episode_steps=5)
    assert vector.max_episode_steps == 5
    actions = np.random.default_rng(0).uniform(-20, 20, (12, 2, 1))
    assert _assert_same_run(sync, vector, actions, seed=0) == 4  # steps 5 and 11, both copies
    # make_vec passes the registered length, which equals the episode's own
    assert gym.make_vec(CART, 2).max_episode_steps == 100


def test_human_render_mode_is_refused_by_name():
    for make in (lambda: gym.make(CART, render_mode="human"),
                 lambda: gym.make_vec(CART, 2, render_mode="human"),
                 lambda: gym.make_vec(CART, 2, vectorization_mode="sync", render_mode="human")):
        with pytest.raises(ValueError, match=r"render_mode 'human' .*not supported.*rgb_array"):
            make()
    env = gym.make(CART, render_mode="rgb_array_list")  # gymnasium's RenderCollection
    env.reset(seed=0)
    env.step(np.zeros(1))
    frames = env.render()
    assert len(frames) == 2 and frames[0].shape[2] == 3


def test_wrong_length_x0_option_names_x0_and_the_state_size():
    env = gym.make(CART)
    with pytest.raises(ValueError, match=r"option 'x0' must have shape \(4,\).*cartpole.*"
                                         r"nx = 4: x, theta.*got length 2"):
        env.reset(options={"x0": [0, 0]})
    envs = gym.make_vec(CART, 2)
    with pytest.raises(ValueError, match=r"shape \(4,\) or \(2, 4\).*got shape \(3, 4\)"):
        envs.reset(options={"x0": np.zeros((3, 4))})
    obs, _ = envs.reset(options={"x0": [[1.0, 0, 0, 0], [2.0, 0, 0, 0]]})
    np.testing.assert_array_equal(obs[:, 0], [1.0, 2.0])


def test_what_a_task_fixes_is_refused_by_name():
    with pytest.raises(ValueError, match=r"^dt cannot be given with task 'cartpole/swingup'.*"
                                         r"dt = 0.05 s.*takes steps, preview") as info:
        gym.make(CART, dt=0.01)
    assert "not both" not in str(info.value)
    with pytest.raises(ValueError, match=r"give either task or plant and cost, not both"):
        PlantEnv(pendulum_plant(), task="cartpole/swingup")


def test_bad_dtype_and_unbounded_normalized_actions_are_refused():
    with pytest.raises(ValueError, match=r"dtype must be one of float64, float32.*int32"):
        gym.make(CART, dtype=np.int32)
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    free = Plant.from_expressions(x=x, u=u, xdot=u, name="integrator")  # no input bounds
    with pytest.raises(ValueError, match=r"normalize_actions=True.*finite.*u_min=\[-inf\]"):
        PlantEnv(free, QuadraticCost([1.0], [1.0]), dt=0.1, steps=5, x0=[0.0],
                 normalize_actions=True)
    with pytest.raises(ValueError, match=r"max_episode_steps must be a positive integer"):
        PlantVectorEnv(2, task="cartpole/swingup", max_episode_steps=0)


def test_expert_baseline_beats_zero_actions_by_a_wide_margin():
    from octoolbox.envs import episode_return, expert_policy, expert_return

    # the expert on the float32 env with normalized actions: its inputs are mapped back
    rl = gym.make(CART, **_rl_options())
    states, policy = [], expert_policy(rl)
    expert = episode_return(rl, policy, seed=0, states=states)
    zero = episode_return(gym.make(CART), lambda obs: np.zeros(1), seed=0)
    # the return is minus the protocol metric: success is a cost of at most 100
    assert -expert <= 10 and -zero >= 50 and -expert <= 0.1 * -zero
    X = np.array(states)
    assert X.shape == (101, 4)
    assert abs(X[-1, 0]) < 0.25 and abs(math.remainder(X[-1, 1], 2 * math.pi)) < 0.1  # upright
    # the policy is reset per episode: used again, it does what a fresh expert does
    assert episode_return(rl, policy, seed=1) == expert_return(rl, seed=1)
    with pytest.raises(ValueError, match=r"no task and no expert"):
        expert_return(pendulum_env(), seed=0)
    with pytest.raises(TypeError, match=r"single gymnasium environment"):
        episode_return(gym.make_vec(CART, 2), lambda obs: obs)
