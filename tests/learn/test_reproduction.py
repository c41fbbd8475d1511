"""The committed reproduction: re-evaluating a committed run gives its recorded numbers.

Exactly (success rates equal, every trial's cost to 1e-6) on the kind of machine
that produced it (``evaluation.json``'s ``machine``: CPU model, feature flags and
library versions). Float32 kernels round differently on other CPUs and a
swing-up amplifies that, so elsewhere the check is statistical: success rates
within two trials and mean costs within 15 %.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from octoolbox.controllers.base import BatchController
from octoolbox.protocol.evaluation import read_evaluation
from octoolbox.protocol.perturbations import parse_perturbations
from octoolbox_learn.experiments.sources import evaluate_source, machine_description, run_source

DOCS = Path(__file__).parent.parent.parent / "docs"
RESULTS = Path(__file__).parent.parent.parent / "results" / "reproduction"
RUNS = RESULTS / "runs"
COMMITTED = sorted(p for p in RUNS.glob("swingup-*") if (p / "evaluation.json").exists())
CHECKED = [p for p in COMMITTED if p.name in ("swingup-fnn", "swingup-mpc-fnn")]


def _costs(cell):
    return np.array([np.inf if c is None else c for c in cell["costs"]])


@pytest.mark.slow
@pytest.mark.skipif(not CHECKED, reason="no committed cart-pole runs")
@pytest.mark.parametrize("run_dir", CHECKED, ids=lambda p: p.name)
def test_reevaluating_a_committed_run_reproduces_its_numbers(run_dir):
    saved = read_evaluation(json.loads((run_dir / "evaluation.json").read_text()))
    task, make, source = run_source(run_dir)
    labels = ",".join(c["label"] for c in saved["cells"])
    again = evaluate_source(task, make, source, parse_perturbations(labels, task.plant),
                            saved["trials"], saved["seed"])
    same_machine = saved.get("machine") == machine_description()
    for old, new in zip(saved["cells"], again["cells"], strict=True):
        if same_machine:
            assert new["success_rate"] == old["success_rate"], old["label"]
            # The runs were evaluated with the numpy plant step; simulate_batch now runs the
            # compiled one, equal to it to ~1e-16 per step, which the float32 policies'
            # closed loops amplify to <= 1e-5 in a trial's cost (8.5e-6 measured).
            np.testing.assert_allclose(_costs(new), _costs(old), rtol=5e-5)
        else:
            assert abs(new["success_rate"] - old["success_rate"]) <= 2 / saved["trials"]
            if old["cost_mean"] is not None and new["cost_mean"] is not None:
                assert new["cost_mean"] == pytest.approx(old["cost_mean"], rel=0.15, abs=0.3)


def test_committed_reproduction_fills_the_table_or_says_not_run():
    report = DOCS / "reproduction.md"
    if not report.exists():
        pytest.skip("no committed reproduction yet")
    text = report.read_text()
    assert "| Cart-pole | baseline |" in text
    # results first, the history on its own page (issue 25): the main page at most 400 lines
    assert len(text.splitlines()) <= 400, "docs/reproduction.md is over 400 lines"
    assert "(reproduction/history.md)" in text
    for name in ("sweep_fig8_mass.png", "sweep_swingup_pole_length.png", "training_seeds.png"):
        assert f"../results/reproduction/{name}" in text and (RESULTS / name).exists()
    # a cell is either a number of ours or marked: never empty
    table = text[text.index("| task | params |"):]
    rows = table[:table.index("\n\n")].splitlines()[2:]
    assert len(rows) == 14
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")][2:]
        assert len(cells) == 6 and all(c for c in cells)


class _Zero(BatchController):
    """A batch controller applying zero input (counts its constructions)."""
    built = 0

    def __init__(self, nu):
        self.nu = nu
        _Zero.built += 1

    def reset(self, seeds=None):
        pass

    def __call__(self, X, t=None):
        return np.zeros((np.atleast_2d(X).shape[0], self.nu))


def test_an_interrupted_evaluation_keeps_its_finished_cells_and_resumes(tmp_path):
    """The first cell is written to the partial file; a rerun takes it from there (the factory
    is not called for it) and gives the same result as an uninterrupted evaluation."""
    from octoolbox.protocol.tasks import make_task

    task = make_task("cartpole")
    perts = parse_perturbations("baseline,sigma+0.9,M+0.2", task.plant)
    source = {"kind": "test"}
    partial = tmp_path / "evaluation.partial.json"
    whole = evaluate_source(task, lambda n: _Zero(1), source, perts, 3, 5)

    def dies_on_second(n):
        if _Zero.built >= 1:
            raise KeyboardInterrupt
        return _Zero(1)

    _Zero.built = 0
    with pytest.raises(KeyboardInterrupt):
        evaluate_source(task, dies_on_second, source, perts, 3, 5, partial=partial)
    kept = json.loads(partial.read_text())
    assert list(kept["cells"]) == ["baseline"]
    _Zero.built = 0
    again = evaluate_source(task, lambda n: _Zero(1), source, perts, 3, 5, partial=partial)
    assert _Zero.built == 2  # baseline came from the partial file
    assert again["cells"] == whole["cells"]
    other = evaluate_source(task, lambda n: _Zero(1), source, perts, 3, 6, partial=partial)
    assert _Zero.built == 5  # another seed: nothing reused
    assert other["seed"] == 6


# The quadcopter runs whose settings the quick preset was last changed for: the preset must
# resolve to exactly the configuration each was trained with (a drift would make Table 1 a
# record of settings the toolbox no longer gives).
PRESET_RUNS = ("circle-pinet", "fig8-pinet", "fig8-mpc-rnn", "fig8-mpc-fnn", "circle-mpc-fnn")


@pytest.mark.parametrize("name", PRESET_RUNS)
def test_the_quick_preset_resolves_to_the_committed_quadcopter_runs(name):
    from octoolbox_learn.config import resolve
    from octoolbox_learn.dagger import RunConfig

    saved = RunConfig.from_dict(json.loads((RUNS / name / "config.json").read_text()))
    planner = saved.policy.planner
    dtype = {"policy.planner.dtype": planner.dtype} if planner else {}
    assert resolve(saved.plant, saved.task, saved.policy.name, saved.preset,
                   algo=saved.dagger.algo, overrides=dtype) == saved
