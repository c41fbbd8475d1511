"""The names a run is made of, in one torch-free place (the CLI's choices come from here).

Policies, imitation algorithms, presets, and the paper's tasks with their plants. Importing
this module imports nothing else, so ``octool --help`` and a core install without torch can
list them.
"""

from __future__ import annotations

POLICY_NAMES = ("pinet", "mpc-rnn", "mpc-fnn", "rnn", "fnn")
"""The learned policies (:mod:`octoolbox_learn.policies`)."""

PLANNING_POLICIES = frozenset({"pinet"})
"""The policies that plan with a learned model (``PolicyConfig.planner``)."""

FLAT_PLANNER_FIELDS = {"samples": "samples", "iterations": "iterations",
                       "temperature": "temperature", "noise_std": "noise_std",
                       "rollout_dtype": "dtype", "antithetic": "antithetic",
                       "cost_init": "cost_init", "noise_knots": "noise_knots",
                       "cost_inputs": "cost_inputs"}
"""The planner's fields as formats 1 and 2 of ``config.json`` and checkpoints held them flat in
the policy's section (old name -> ``PlannerConfig`` field)."""


def nest_planner(policy: dict) -> dict:
    """A policy section of any format in today's: the flat planner fields moved into
    ``planner`` for a planning policy, dropped for the others (they were unused defaults)."""
    policy = dict(policy)
    flat = {new: policy.pop(old) for old, new in FLAT_PLANNER_FIELDS.items() if old in policy}
    if flat and policy.get("name") in PLANNING_POLICIES:
        policy["planner"] = flat
    return policy


ALGORITHMS = ("mpc-dagger", "dagger", "supervised")
"""The imitation algorithms (:mod:`octoolbox_learn.dagger`)."""

PRESETS = ("quick", "paper", "smoke")
"""Run configurations (:mod:`octoolbox_learn.config`)."""

PLANT_OF_TASK = {"circle": "quad", "fig8": "quad", "swingup": "cartpole"}
"""The paper's tasks and the plant each runs on."""

TASKS = tuple(PLANT_OF_TASK)
"""The paper's tasks."""

PLANTS = ("cartpole", "quad")
"""The plants the paper's tasks run on (``quad`` is the quadcopter)."""
