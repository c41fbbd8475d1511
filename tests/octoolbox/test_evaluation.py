"""The evaluation splits, the one success rule and the evaluation.json format."""

import json

import numpy as np
import pytest

from octoolbox.protocol.evaluation import (
    EVALUATION_FORMAT,
    TEST_SEED,
    VALIDATION_SEEDS,
    CellResult,
    evaluation_header,
    read_evaluation,
    summarize,
    trial_initial_states,
    trial_seeds,
)
from octoolbox.protocol.metrics import FAILURE_THRESHOLD, is_success
from octoolbox.protocol.tasks import make_task
from octoolbox_learn.dagger import validation_seed

TRIALS = 128  # a Table 1 cell's, and the most a validation evaluation uses per seed


# ---------------------------------------------------------------- the validation split
def _seed_set(seed, n=TRIALS):
    return {int(s) for s in trial_seeds(seed, n)}


def test_validation_trial_seeds_are_disjoint_from_the_test_trials():
    """Enumerate every trial seed of every validation `--seed` (128 trials each) and of
    DAgger's validation episodes (training seeds 0-9) against the 128 test trials'."""
    test = _seed_set(TEST_SEED)
    assert len(test) == TRIALS  # no seed repeats within the test trials either
    assert TEST_SEED not in VALIDATION_SEEDS and len(VALIDATION_SEEDS) >= 10
    for seed in VALIDATION_SEEDS:
        assert not test & _seed_set(seed), f"--seed {seed} shares a trial seed with --seed 0"
    for training_seed in range(10):
        val = validation_seed(training_seed)
        assert val != TEST_SEED
        assert not test & _seed_set(val), f"validation episodes of training seed {training_seed}"


def test_fewer_trials_are_a_prefix_of_the_enumerated_ones():
    """An evaluation of n <= 128 trials uses the first n of the 128 enumerated seeds, so the
    enumeration above covers it (DAgger validates on 32)."""
    for seed in (TEST_SEED, VALIDATION_SEEDS[0], validation_seed(0)):
        full = trial_seeds(seed, TRIALS)
        for n in (1, 32, 64, TRIALS):
            np.testing.assert_array_equal(trial_seeds(seed, n), full[:n])


@pytest.mark.parametrize("task_name", ["swingup", "circle"])
def test_validation_initial_states_are_not_the_test_initial_states(task_name):
    """The initial states (and x0 offsets) come from streams keyed by the evaluation seed:
    no validation start equals a test start."""
    from octoolbox.protocol.perturbations import parse_perturbations

    task = make_task("cartpole" if task_name == "swingup" else "quad", task_name)
    pert = None if task_name == "swingup" else parse_perturbations("x0+0.5", task)[0]
    test, _ = trial_initial_states(task, TRIALS, TEST_SEED, pert)
    test_rows = {tuple(row) for row in test}
    for seed in list(VALIDATION_SEEDS[:20]) + [validation_seed(0)]:
        X0, _ = trial_initial_states(task, TRIALS, seed, pert)
        assert not test_rows & {tuple(row) for row in X0}, seed


# ---------------------------------------------------------------- the one success rule
EDGE = [FAILURE_THRESHOLD, np.nextafter(FAILURE_THRESHOLD, np.inf),
        np.nextafter(FAILURE_THRESHOLD, 0), 0.0, np.inf, np.nan, -np.inf]
EXPECTED = [True, False, True, True, False, False, False]  # by the protocol's words


def test_a_cost_exactly_at_the_threshold_succeeds_in_summarize():
    cell = summarize("edge", [FAILURE_THRESHOLD], FAILURE_THRESHOLD)
    assert cell.successes == 1 and cell.success_rate == 1.0
    assert cell.cost_mean == FAILURE_THRESHOLD
    above = summarize("edge", [np.nextafter(FAILURE_THRESHOLD, np.inf)], FAILURE_THRESHOLD)
    assert above.successes == 0


def test_summarize_is_success_and_task_success_agree_on_the_edges():
    task = make_task("cartpole", "swingup")
    assert [is_success(c) for c in EDGE] == EXPECTED
    assert list(is_success(np.array(EDGE))) == EXPECTED
    assert [task.success(c) for c in EDGE] == EXPECTED
    cell = summarize("edge", EDGE, FAILURE_THRESHOLD)
    assert cell.successes == sum(EXPECTED)
    assert cell.success_rate == sum(EXPECTED) / len(EDGE)


# ---------------------------------------------------------------- evaluation.json
def test_cells_are_written_as_fractions_under_format_2():
    cell = summarize("baseline", [1.0, 2.0, 300.0], 100.0)
    d = cell.as_dict()
    assert d["success_rate"] == 2 / 3 and d["successes"] == 2
    assert CellResult.from_dict(d).as_dict() == d
    header = evaluation_header("quadcopter", "circle", {"policy": "fnn"}, 128, 0)
    assert list(header)[0] == "format" and header["format"] == EVALUATION_FORMAT == 2
    assert header["plant"] == "quad"
    assert evaluation_header("cartpole", "swingup", {}, 1, 0)["plant"] == "cartpole"


def _old_cell(label, successes, trials):
    # written by hand as the committed files were: percent, no format key
    return {"label": label, "trials": trials, "successes": successes,
            "success_rate": 100.0 * successes / trials, "cost_mean": 1.0, "cost_std": 0.0,
            "costs": [1.0] * trials}


def test_the_old_percent_format_reads_as_fractions():
    old = {"plant": "quadcopter", "task": "circle", "source": {}, "trials": 128, "seed": 0,
           "cells": [_old_cell("baseline", 127, 128)],
           "sweep": {"name": "mass", "values": [1.0], "cells": [_old_cell("mass=1.0", 64, 128)]}}
    new = read_evaluation(json.loads(json.dumps(old)))
    assert new["format"] == 2 and new["plant"] == "quad"
    assert new["cells"][0]["success_rate"] == 127 / 128
    assert new["sweep"]["cells"][0]["success_rate"] == 0.5
    assert read_evaluation(new) == new  # reading the current format changes nothing
    # without the counts, percent (format 1) and fraction (format 2) by the format key
    bare = {"label": "x", "success_rate": 50.0}
    assert read_evaluation({"cells": [bare]})["cells"][0]["success_rate"] == 0.5
    assert read_evaluation({"format": 2, "cells": [{"label": "x", "success_rate": 0.25}]}
                           )["cells"][0]["success_rate"] == 0.25


def test_bad_evaluation_files_are_refused_by_name():
    wrong = {"cells": [{**_old_cell("baseline", 1, 2), "success_rate": 0.5}]}  # fraction, v1
    with pytest.raises(ValueError, match=r"run/evaluation.json.*'baseline'.*1 of 2"):
        read_evaluation(wrong, "run/evaluation.json")
    with pytest.raises(ValueError, match=r"f.json: unknown evaluation format 3"):
        read_evaluation({"format": 3, "cells": []}, "f.json")
    with pytest.raises(ValueError, match="outside"):
        read_evaluation({"format": 2, "cells": [{"label": "x", "success_rate": 50.0}]})
