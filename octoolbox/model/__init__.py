"""The model layer: parameter records, plants, integrators and costs."""
