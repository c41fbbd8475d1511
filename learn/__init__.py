"""Imitation learning of MPC experts (Pereira et al. 2018, sections 3-5).

Modules
-------
policies     the five learned policies (``pinet``, ``mpc-rnn``, ``mpc-fnn``, ``rnn``, ``fnn``)
pinet        PI-Net: a differentiable MPPI planner on learned abstract dynamics and cost
experts      the ``SequenceExpert`` protocol and adapters for the toolbox's planners
controllers  trained policies as (batched) controllers for ``octoolbox.simulation``
datasets     the aggregated DAgger dataset (episodes of states and control sequences)
training     minibatch Adam over a dataset
dagger       vanilla DAgger, MPC-DAgger and the supervised baseline, resumable
presets      the ``paper`` and ``quick`` configurations

torch is imported here (``learn`` is the torch half of the project); the
toolbox is used only through its public modules (protocol trials and their
scores: ``octoolbox.evaluation``).
"""
