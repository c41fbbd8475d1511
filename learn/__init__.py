"""Imitation learning of MPC experts (Pereira et al. 2018, sections 3-5).

Modules
-------
names        the names of policies, algorithms, presets and tasks (torch-free)
policies     the five learned policies (``pinet``, ``mpc-rnn``, ``mpc-fnn``, ``rnn``, ``fnn``);
             ``policies.pinet``: a differentiable MPPI planner on learned dynamics and cost
experts      the ``SequenceExpert`` protocol and adapters for the toolbox's planners
controllers  trained policies as (batched) controllers for ``octoolbox.simulation``
datasets     the aggregated DAgger dataset (episodes of states and control sequences)
training     minibatch Adam over a dataset
dagger       the imitation loop: vanilla DAgger, MPC-DAgger and the supervised baseline
rundir       a run's directory: its checks, resume state and atomic commits
presets      the ``paper`` and ``quick`` configurations
runfiles     atomic writes and reads of run files that name a damaged file
sources      a trained run or an expert, evaluated over perturbations (resumable by cell)
reproduce    the whole Table 1 reproduction
executor     pieces of work with needs, run in this process, on local workers or on Ray
report       Table 1, the sweeps and Figure 6 from evaluation files
reach        how far a sequence policy can move its input toward the expert's plan
paper        the paper's published numbers (Table 1 and the sweeps)

torch is imported here (``learn`` is the torch half of the project); the
toolbox is used only through its public modules (protocol trials and their
scores: ``octoolbox.evaluation``).
"""
