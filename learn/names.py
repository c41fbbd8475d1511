"""The names a run is made of, in one torch-free place (the CLI's choices come from here).

Policies, imitation algorithms, presets, and the paper's tasks with their plants. Importing
this module imports nothing else, so ``octool --help`` and a core install without torch can
list them.
"""

from __future__ import annotations

POLICY_NAMES = ("pinet", "mpc-rnn", "mpc-fnn", "rnn", "fnn")
"""The learned policies (:mod:`learn.policies`)."""

PLANNING_POLICIES = frozenset({"pinet"})
"""The policies that plan with a learned model (``PolicyConfig.planner``)."""

ALGORITHMS = ("mpc-dagger", "dagger", "supervised")
"""The imitation algorithms (:mod:`learn.dagger`)."""

PRESETS = ("quick", "paper", "smoke")
"""Run configurations (:mod:`learn.presets`)."""

PLANT_OF_TASK = {"circle": "quad", "fig8": "quad", "swingup": "cartpole"}
"""The paper's tasks and the plant each runs on."""

TASKS = tuple(PLANT_OF_TASK)
"""The paper's tasks."""

PLANTS = ("cartpole", "quad")
"""The plants the paper's tasks run on (``quad`` is the quadcopter)."""
