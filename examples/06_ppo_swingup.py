"""
PPO with stable-baselines3 on the swing-up, against the MPC expert
==================================================================

Train stable-baselines3's PPO on ``octoolbox/CartPoleSwingUp-v0`` for a few thousand steps
and compare its return with the task's MPC expert (the MPPI of the protocol) and with doing
nothing. The return is minus the protocol's swing-up cost (``hypot(x, theta)`` summed over
the second half of the episode), so 0 is perfect and an episode succeeds at a cost of at
most 100.

This run is **far from converged**: 5,000 PPO steps are 50 episodes, enough to execute in
the documentation build in about a minute on one core. A policy that swings the pole up
from any state needs on the order of a million steps (``n_envs`` parallel copies, a larger
``n_steps`` and a tuned learning rate and entropy bonus); expect its return to approach the
expert's only then.

Run: ``python examples/06_ppo_swingup.py`` (needs ``pip install 'octoolbox[docs]'`` for
stable-baselines3; writes PNGs to ``out/examples``).
"""

import os
import sys
from pathlib import Path

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import octoolbox.envs  # noqa: F401  (registers the ids)
from octoolbox.envs import episode_return, expert_policy

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))
out.mkdir(parents=True, exist_ok=True)
ENV_ID = "octoolbox/CartPoleSwingUp-v0"
SEEDS = [100, 101, 102]  # evaluation episodes (initial states the training never drew)


def make_env():
    """The RL view of the task: float32 observations, actions in [-1, 1] (the force's
    bounds, [-20, 20] N, mapped affinely)."""
    return gym.make(ENV_ID, dtype=np.float32, normalize_actions=True)


def evaluate(policy):
    """Mean return over :data:`SEEDS` and the states of the first episode."""
    states = []
    returns = [episode_return(env, policy, seed=s, states=states if s == SEEDS[0] else None)
               for s in SEEDS]
    return float(np.mean(returns)), np.array(states)


def plot(results, path):
    """Cart position and pole angle from upright of the first evaluation episode of each policy."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for label, (mean, X) in results.items():
        t = 0.05 * np.arange(len(X))
        axes[0].plot(t, X[:, 0], label=f"{label} (mean return {mean:.1f})")
        axes[1].plot(t, np.abs(np.arctan2(np.sin(X[:, 1]), np.cos(X[:, 1]))), label=label)
    axes[0].set(xlabel="time [s]", ylabel="cart position x [m]")
    axes[1].set(xlabel="time [s]", ylabel="pole angle from upright |theta| [rad]")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Swing-up from the initial state of seed {SEEDS[0]}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# %%
# The baselines on the evaluation episodes: the MPC expert
# (:func:`octoolbox.envs.expert_policy` builds it from the task with
# :func:`octoolbox.protocol.experts.build_expert`; it reads the plant's state and maps its force
# into ``[-1, 1]``) and the zero action.
env = make_env()
results = {
    "MPC expert": evaluate(expert_policy(env)),
    "zero action": evaluate(lambda obs: np.zeros(1, np.float32)),
}
for label, (mean, _) in results.items():
    print(f"{label}: mean return {mean:.2f}")

# %%
# PPO, if stable-baselines3 is installed (it is in the ``docs`` extra, not in the test
# environment, where the script stops here).
try:
    from stable_baselines3 import PPO
except ImportError:
    plot(results, out / "06_ppo_swingup.png")
    print("stable-baselines3 is not installed (pip install 'octoolbox[docs]'): PPO skipped")
    sys.exit(0)

# %%
# A few thousand steps of PPO on one environment (:data:`STEPS`); the evaluation is
# deterministic (the mean action).
STEPS = 5000
model = PPO("MlpPolicy", make_env(), n_steps=500, batch_size=100, n_epochs=5, seed=0,
            device="cpu", verbose=0)
model.learn(total_timesteps=STEPS)
results["PPO"] = evaluate(lambda obs: model.predict(obs, deterministic=True)[0])
print(f"PPO after {STEPS} steps: mean return {results['PPO'][0]:.2f} "
      "(far from converged; see the text)")

# %%
# The expert swings the pole up and centres the cart within the first half of the episode,
# the half the cost scores; PPO, this early in its training, has not learned to.
plot(results, out / "06_ppo_swingup.png")
