"""Imitation learning of MPC experts (Pereira et al. 2018, sections 3-5).

Modules
-------

===========  ==============================================================================
names        the names of policies, algorithms, presets and tasks (torch-free)
policies     the five learned policies (``pinet``, ``mpc-rnn``, ``mpc-fnn``, ``rnn``, ``fnn``);
             ``policies.pinet``: a differentiable MPPI planner on learned dynamics and cost
experts      the ``SequenceExpert`` protocol and adapters for the toolbox's planners
controllers  trained policies as (batched) controllers for ``octoolbox.simulation``
datasets     the aggregated DAgger dataset (episodes of states and control sequences)
training     minibatch Adam over a dataset
dagger       the imitation loop: vanilla DAgger, MPC-DAgger and the supervised baseline
rundir       a run's directory: its checks, resume state and atomic commits
config       a run's configuration as data: task-derived defaults, the presets' named
             entries, the ``SECTION.FIELD=VALUE`` parser (:func:`octoolbox_learn.config.resolve`)
runfiles     atomic writes and reads of run files that name a damaged file
sources      a trained run or an expert, evaluated over perturbations (resumable by cell)
reproduce    the whole Table 1 reproduction
executor     pieces of work with needs, run in this process, on local workers or on Ray
report       Table 1, the sweeps and Figure 6 from evaluation files
reach        how far a sequence policy can move its input toward the expert's plan
paper        the paper's published numbers (Table 1 and the sweeps)
===========  ==============================================================================

``learn`` is the torch half of the project (its modules import torch; this one does not);
the toolbox is used only through its public modules (protocol trials and their
scores: ``octoolbox.protocol.evaluation``).

The short route from Python, for any registered plant and task::

    import octoolbox_learn
    result = octoolbox_learn.train("pendulum/upright", "mpc-fnn", out="runs/pendulum-mpcfnn")
    controller = octoolbox_learn.load("runs/pendulum-mpcfnn")   # a controller simulate() takes
"""

from __future__ import annotations

import os
from typing import Any


def train(task: str, policy: str, out: str | os.PathLike, *, preset: str = "quick",
          algo: str | None = None, overrides: Any = (), seed: int = 0, device: str = "cpu",
          resume: bool = False, progress: bool = True) -> Any:
    """Train ``policy`` by imitation of ``task``'s expert; the run's files go to ``out``.

    Parameters
    ----------
    task : str
        ``"PLANT/TASK"`` of a registered task (:func:`octoolbox.protocol.tasks.register_task`), or a
        task name one plant alone has (the paper's ``"circle"``, ``"fig8"``, ``"swingup"``).
    policy : str
        One of :data:`octoolbox_learn.names.POLICY_NAMES`.
    out : path
        The run directory (``config.json``, ``metrics.jsonl``, ``policy.pt``, ...).
    preset, algo, overrides, seed, device
        As :func:`octoolbox_learn.config.resolve` (``overrides``: ``{"SECTION.FIELD": value}`` or
        ``"SECTION.FIELD=VALUE"`` strings).
    resume : bool
        Continue the run in ``out`` after its last completed iteration.
    progress : bool
        Progress bars and one line per iteration.

    Returns
    -------
    octoolbox_learn.dagger.RunResult
        The best iteration's policy, its index and every iteration's metrics.
    """
    from octoolbox.protocol.tasks import find_task, make_task
    from octoolbox_learn.config import resolve
    from octoolbox_learn.dagger import run

    plant, name = find_task(task)
    built = make_task(plant, name)
    config = resolve(plant, built, policy, preset, algo=algo, overrides=overrides, seed=seed,
                     device=device)
    return run(config, out, resume, task=built, progress=progress,
               log=None if progress else (lambda line: None))


def load(run_dir: str | os.PathLike, device: str | None = None) -> Any:
    """The trained policy of ``run_dir`` as a controller for
    :func:`octoolbox.simulation.simulate` and ``simulate_batch``.

    The controller (:class:`octoolbox_learn.controllers.PolicyController`) is called as
    ``controller(x, t)`` with one state ``(nx,)`` or a batch ``(B, nx)`` and returns the
    clamped control(s) in the plant's input units; ``controller.task`` is the run's task
    (rebuilt by name from ``config.json``, so its module must be imported first), and
    ``reset()`` starts a new episode. ``device`` is where the policy runs (default: the CPU).
    """
    from octoolbox_learn.experiments.sources import run_source

    _, make, _ = run_source(run_dir, device=device)
    return make(1)
