"""The paper's experiment pipeline: evaluation sources, the reproduction, the report, the
paper's numbers, the tuning search and the reach diagnostic."""
