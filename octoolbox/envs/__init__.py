"""Gymnasium environments of the toolbox's plants and tasks (the ``envs`` extra).

``import octoolbox.envs`` registers :data:`ENV_IDS`, each with the protocol's episode
length as ``spec.max_episode_steps``::

    import gymnasium as gym
    import numpy as np
    import octoolbox.envs

    env = gym.make("octoolbox/CartPoleSwingUp-v0")
    envs = gym.make_vec("octoolbox/QuadcopterCircle-v0", 64,
                        vectorization_mode="vector_entry_point")
    rl = gym.make("octoolbox/CartPoleSwingUp-v0", dtype=np.float32, normalize_actions=True)

:class:`PlantEnv` wraps any plant and cost, a user's own plant included;
:class:`PlantVectorEnv` steps many copies with one lowered numpy call per step.
Actions are inputs in physical units (the input bounds are the action space), or
``[-1, 1]`` mapped affinely onto the bounds with ``normalize_actions=True``;
observations and actions are float64, or float32 with ``dtype=np.float32``.
The observation is the state, then for tracking tasks the previewed reference
relative to the state; the reward is minus the protocol's per-step cost;
``terminated`` on divergence, ``truncated`` at the episode length; reset options
``params``, ``noise_std``, ``perturbation``, ``x0``, ``t0`` (details in
:mod:`octoolbox.envs.episodes` and ``docs/environments.md``). ``render_mode`` is
``None`` or ``"rgb_array"`` (``"human"`` is refused).

The MPC expert of the task (:func:`octoolbox.protocol.experts.build_expert`) is the baseline a
learned policy is measured against; :func:`expert_return` runs it on one episode,
:func:`expert_policy` makes it a policy ``obs -> action`` and :func:`episode_return` runs
any such policy::

    from octoolbox.envs import episode_return, expert_return

    expert = expert_return(env, seed=0)                      # MPPI on the swing-up
    zero = episode_return(env, lambda obs: np.zeros(1), seed=0)
"""

from __future__ import annotations

try:
    import gymnasium as gym
except ImportError as exc:
    raise ImportError(
        "octoolbox.envs needs gymnasium, which is not installed: pip install 'octoolbox[envs]'",
        name="gymnasium",
    ) from exc

from octoolbox.envs.baselines import ExpertPolicy, episode_return, expert_policy, expert_return
from octoolbox.envs.episodes import OPTION_KEYS, EpisodeSpec, cost_spec, task_spec
from octoolbox.envs.plant_env import PlantEnv
from octoolbox.envs.vector import PlantVectorEnv
from octoolbox.protocol.tasks import CARTPOLE_STEPS, QUAD_TEST_STEPS

#: Registered environment ids and the ``"plant/task"`` each one runs.
ENV_IDS: dict[str, str] = {
    "octoolbox/CartPoleSwingUp-v0": "cartpole/swingup",
    "octoolbox/QuadcopterCircle-v0": "quadcopter/circle",
    "octoolbox/QuadcopterFigure8-v0": "quadcopter/fig8",
}

#: The test-episode length [steps] of each task of :data:`ENV_IDS` (``docs/protocol.md``).
EPISODE_STEPS: dict[str, int] = {
    "cartpole/swingup": CARTPOLE_STEPS,
    "quadcopter/circle": QUAD_TEST_STEPS,
    "quadcopter/fig8": QUAD_TEST_STEPS,
}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with gymnasium (done on import; repeated calls are no-ops).

    Each spec's ``max_episode_steps`` is the task's test-episode length (the cart-pole's
    100 steps, the quadcopter's 750), so ``gym.make`` adds gymnasium's ``TimeLimit`` at the
    length the environment truncates at itself.
    """
    for env_id, task in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                env_id,
                entry_point="octoolbox.envs.plant_env:make_env",
                vector_entry_point="octoolbox.envs.vector:PlantVectorEnv",
                max_episode_steps=EPISODE_STEPS[task],
                kwargs={"task": task},
            )


register_envs()

__all__ = [
    "ENV_IDS",
    "EPISODE_STEPS",
    "ExpertPolicy",
    "OPTION_KEYS",
    "EpisodeSpec",
    "PlantEnv",
    "PlantVectorEnv",
    "cost_spec",
    "episode_return",
    "expert_policy",
    "expert_return",
    "register_envs",
    "task_spec",
]
