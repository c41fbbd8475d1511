"""The report's trajectory figure (the paper's Figure 6) from trained figure-of-8 runs."""

import json
import shutil

import numpy as np
import pytest

from octoolbox.protocol.perturbations import parse_perturbations
from octoolbox_learn.config import resolve
from octoolbox_learn.dagger import run
from octoolbox_learn.experiments.report import load_evaluation, run_directory, write_report
from octoolbox_learn.experiments.sources import evaluate_source, run_source
from octoolbox_learn.runfiles import write_json


@pytest.fixture(scope="module")
def fig8_runs(tmp_path_factory):
    """Tiny figure-of-8 runs of the two Figure 6 policies, each with an evaluation."""
    root = tmp_path_factory.mktemp("fig8")
    for policy in ("fnn", "mpc-rnn"):
        config = resolve("quad", "fig8", policy, "quick", overrides={"dagger.iterations": 1,
                                                                     "train.epochs": 1,
                                                                     "dagger.episodes": 2})
        run(config, root / policy, progress=False, log=lambda _: None)
        task, make, source = run_source(root / policy)
        perts = parse_perturbations("baseline", task.plant)
        write_json(root / policy / "evaluation.json", evaluate_source(task, make, source, perts, 2))
    return root


@pytest.mark.slow
def test_report_draws_offset_paths_from_moved_runs(fig8_runs, tmp_path):
    moved = tmp_path / "committed"
    shutil.copytree(fig8_runs, moved)
    shutil.rmtree(fig8_runs / "fnn")  # the recorded run_dir no longer exists: use where it is now
    evaluations = [load_evaluation(moved / p) for p in ("fnn", "mpc-rnn")]
    assert run_directory(evaluations[0]) == moved / "fnn"
    report = write_report(evaluations, tmp_path / "report")
    text = report.read_text()
    assert "![figure-of-8 from offset initial positions](paths_fig8_x0.png)" in text
    assert "| Quad fig-8 | FNN | 1 |" in text  # wall times read from the moved run's metrics
    import matplotlib.image as mpimg

    image = mpimg.imread(tmp_path / "report" / "paths_fig8_x0.png")
    assert image.shape[1] > 1.6 * image.shape[0]  # two panels side by side


def test_offset_trials_start_half_a_metre_from_the_curve():
    """The figure's trials are the protocol's x0+0.5 trials: a 0.5 m sphere around the curve."""
    from octoolbox.protocol.evaluation import trial_initial_states
    from octoolbox.protocol.tasks import make_task

    task = make_task("quad", "fig8")
    offset = parse_perturbations("x0+0.5", task)[0]
    X0, t0 = trial_initial_states(task, 8, 0, offset)
    on_curve = task.curve.position(np.asarray(t0))
    np.testing.assert_allclose(np.linalg.norm(X0[:, :3] - on_curve, axis=1), 0.5, atol=1e-9)


def test_evaluation_without_its_run_has_no_run_directory(tmp_path):
    write_json(tmp_path / "evaluation.json", {"task": "fig8", "cells": [],
                                              "source": {"policy": "fnn", "run_dir": "gone"}})
    assert run_directory(load_evaluation(tmp_path)) is None
    assert json.loads((tmp_path / "evaluation.json").read_text())["source"]["run_dir"] == "gone"
