"""The committed reproduction: re-evaluating a committed run gives its recorded numbers."""

import json
from pathlib import Path

import numpy as np
import pytest

from learn.reproduce import evaluate_source, run_source
from octoolbox.perturbations import parse_perturbations

RUNS = Path(__file__).parent.parent / "docs" / "reproduction" / "runs"
COMMITTED = sorted(p for p in RUNS.glob("swingup-*") if (p / "evaluation.json").exists())


@pytest.mark.slow
@pytest.mark.parametrize("run_dir", COMMITTED[:2], ids=lambda p: p.name)
def test_reevaluating_a_committed_run_reproduces_its_numbers(run_dir):
    saved = json.loads((run_dir / "evaluation.json").read_text())
    task, make, source = run_source(run_dir)
    labels = ",".join(c["label"] for c in saved["cells"])
    again = evaluate_source(task, make, source, parse_perturbations(labels, task.plant),
                            saved["trials"], saved["seed"])
    for old, new in zip(saved["cells"], again["cells"], strict=True):
        assert new["success_rate"] == old["success_rate"], old["label"]
        old_costs = np.array([np.inf if c is None else c for c in old["costs"]])
        new_costs = np.array([np.inf if c is None else c for c in new["costs"]])
        np.testing.assert_allclose(new_costs, old_costs, rtol=1e-6)


def test_committed_reproduction_is_present_or_marked_not_run():
    report = Path(__file__).parent.parent / "docs" / "reproduction.md"
    if not report.exists():
        pytest.skip("no committed reproduction yet")
    text = report.read_text()
    assert "| Cart-pole | baseline |" in text
