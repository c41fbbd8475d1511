"""The protocol layer: tasks, their target curves, perturbations, metrics, experts,
observations and the evaluation of trials."""
