"""Gymnasium environments of the toolbox's plants and tasks (the ``envs`` extra).

``import octoolbox.envs`` registers :data:`ENV_IDS`::

    import gymnasium as gym
    import octoolbox.envs

    env = gym.make("octoolbox/CartPoleSwingUp-v0")
    envs = gym.make_vec("octoolbox/QuadcopterCircle-v0", 64,
                        vectorization_mode="vector_entry_point")

:class:`PlantEnv` wraps any plant and cost, a user's own plant included;
:class:`PlantVectorEnv` steps many copies with one lowered numpy call per step.
Actions are inputs in physical units (the input bounds are the action space);
the observation is the state, then for tracking tasks the previewed reference
relative to the state; the reward is minus the protocol's per-step cost;
``terminated`` on divergence, ``truncated`` at the episode length; reset options
``params``, ``noise_std``, ``perturbation``, ``x0``, ``t0`` (details in
:mod:`octoolbox.envs.episodes` and ``docs/environments.md``).
"""

from __future__ import annotations

try:
    import gymnasium as gym
except ImportError as exc:
    raise ImportError(
        "octoolbox.envs needs gymnasium, which is not installed: pip install 'octoolbox[envs]'",
        name="gymnasium",
    ) from exc

from octoolbox.envs.episodes import OPTION_KEYS, EpisodeSpec, cost_spec, task_spec
from octoolbox.envs.plant_env import PlantEnv
from octoolbox.envs.vector import PlantVectorEnv

#: Registered environment ids and the ``"plant/task"`` each one runs.
ENV_IDS: dict[str, str] = {
    "octoolbox/CartPoleSwingUp-v0": "cartpole/swingup",
    "octoolbox/QuadcopterCircle-v0": "quadcopter/circle",
    "octoolbox/QuadcopterFigure8-v0": "quadcopter/fig8",
}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with gymnasium (done on import; repeated calls are no-ops)."""
    for env_id, task in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                env_id,
                entry_point="octoolbox.envs.plant_env:PlantEnv",
                vector_entry_point="octoolbox.envs.vector:PlantVectorEnv",
                kwargs={"task": task},
            )


register_envs()

__all__ = [
    "ENV_IDS",
    "OPTION_KEYS",
    "EpisodeSpec",
    "PlantEnv",
    "PlantVectorEnv",
    "cost_spec",
    "register_envs",
    "task_spec",
]
