"""octool evaluate / report: reproducible evaluation files, Table 1 layout, paper numbers."""

import json

import pytest
from click.testing import CliRunner

from octoolbox_cli.main import main
from octoolbox_learn.experiments.paper import SWEEPS, TABLE1
from octoolbox_learn.experiments.report import collect, format_ours, load_evaluation, table_markdown


def test_paper_table_transcription_spot_checks():
    assert len(TABLE1) == 14 and all(len(row) == 6 for row in TABLE1.values())
    assert TABLE1[("circle", "baseline")]["pinet"] == (100.0, 55.0, 16.0)
    assert TABLE1[("fig8", "m+0.3")]["rnn"] == (0.0, None, None)
    assert TABLE1[("swingup", "l+0.2")]["expert"] == (100.0, 3.0, 4.0)
    assert all(len(v) == 11 for sweep in SWEEPS.values() for v in sweep.values())


def test_paper_rows_are_the_tasks_protocol_perturbations():
    # the paper's Table 1 rows (octoolbox_learn.experiments.paper, transcribed) and what the tasks
    # evaluate
    # (Task.protocol_perturbations, which octool evaluate and reproduce use) must agree
    from octoolbox.protocol.tasks import make_task
    from octoolbox_learn.experiments.paper import PERTURBATIONS
    from octoolbox_learn.names import PLANT_OF_TASK

    for task_name, rows in PERTURBATIONS.items():
        task = make_task(PLANT_OF_TASK[task_name], task_name)
        assert task.protocol_perturbations == rows, task_name


def test_table_marks_missing_cells_not_run():
    cell = {"label": "baseline", "success_rate": 96.875, "cost_mean": 2.4, "cost_std": 1.1}
    cells, _ = collect([{"task": "swingup", "source": {"policy": "mpc-fnn"}, "cells": [cell]}])
    text = table_markdown(cells)
    assert "96.9 / 2.4±1.1 (99 / 1±2)" in text
    assert text.count("*not run*") == 14 * 6 - 1
    # in memory a fraction (collect reads the percent of the file above, which has no format)
    assert cells[("swingup", "baseline", "mpc-fnn")]["success_rate"] == 0.96875
    assert format_ours({"success_rate": 0.0, "cost_mean": None, "cost_std": None}) == "0.0 / -"
    assert format_ours({"success_rate": 1.0, "cost_mean": 32.6, "cost_std": 10.9}) == \
        "100.0 / 33±11"


def test_expert_evaluation_is_reproducible_and_reported(tmp_path):
    runner = CliRunner()
    args = ["evaluate", "--expert", "--plant", "cartpole", "--perturb", "baseline,M+0.2",
            "--trials", "3", "--seed", "4", "--out", str(tmp_path / "ev"), "--quiet", "--json"]
    first = runner.invoke(main, args)
    assert first.exit_code == 0, first.output
    saved = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert [c["label"] for c in saved["cells"]] == ["baseline", "M+0.2"]
    assert all(c["trials"] == 3 for c in saved["cells"])
    again = runner.invoke(main, args)
    assert json.loads(again.stdout)["cells"] == saved["cells"]
    rep = runner.invoke(main, ["report", str(tmp_path / "ev"), "--out", str(tmp_path / "rep")])
    assert rep.exit_code == 0, rep.output
    assert "| Cart-pole | baseline |" in (tmp_path / "rep" / "report.md").read_text()


def test_evaluate_usage_errors(tmp_path):
    runner = CliRunner()
    bad = runner.invoke(main, ["evaluate", "--expert", "--plant", "quad", "--perturb", "M+0.2"])
    assert bad.exit_code == 2 and "m+0.3" in bad.output
    missing = runner.invoke(main, ["evaluate", str(tmp_path / "nothing")])
    assert missing.exit_code == 2 and "config.json" in missing.output
    both = runner.invoke(main, ["evaluate"])
    assert both.exit_code == 2
    sweep = runner.invoke(main, ["evaluate", "--expert", "--plant", "cartpole",
                                 "--sweep", "mass=abc"])
    assert sweep.exit_code == 2 and "NAME=START:STOP:STEP" in sweep.output
    report = runner.invoke(main, ["report", str(tmp_path), "--out", str(tmp_path / "r")])
    assert report.exit_code == 2 and "octool evaluate" in report.output


@pytest.mark.slow
def test_reproduce_driver_resumes_and_skips_finished_pieces(tmp_path):
    from octoolbox_learn.experiments.reproduce import reproduce

    lines: list[str] = []
    kwargs = dict(tasks=("swingup",), policies=("fnn",), trials=2,
                  overrides={"iterations": 1, "epochs": 1, "episodes": 4}, progress=False,
                  log=lines.append)
    report = reproduce(tmp_path, **kwargs)
    text = report.read_text()
    assert "| Cart-pole | baseline |" in text and "sweep_swingup_pole_length.png" in text
    first = (tmp_path / "runs" / "swingup-fnn" / "evaluation.json").read_text()
    lines.clear()
    reproduce(tmp_path, **kwargs)
    assert not any(line.startswith("evaluating") for line in lines)  # nothing redone
    assert (tmp_path / "runs" / "swingup-fnn" / "evaluation.json").read_text() == first


def test_report_names_pinet_test_setting_from_the_evaluation_or_the_run(tmp_path):
    """Table 1's PI-Net runs at its trained run's K and U (config.json); an evaluation that set
    its own (octool evaluate --K/--U) is a column of its own, named by its K and U with the
    run's filling what it left unset; a later evaluation of a task replaces an earlier one."""
    from octoolbox_learn.experiments.report import pinet_settings_line, policy_key

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"policy": {"samples": 100, "iterations": 2}}))
    (run / "policy.pt").write_bytes(b"")

    def evaluation(task, K=None, U=None):
        return {"task": task, "cells": [], "loaded_from": str(run),
                "source": {"kind": "policy", "policy": "pinet", "K": K, "U": U}}

    line = pinet_settings_line([evaluation("swingup", K=2000), evaluation("circle")])
    assert line.endswith("Quad circle K = 100, U = 2.")
    assert policy_key(evaluation("swingup", K=2000)) == "pinet@K=2000,U=2"
    assert policy_key(evaluation("circle", U=1)) == "pinet@K=100,U=1"
    assert policy_key(evaluation("circle")) == "pinet"
    float32 = evaluation("circle")
    float32["source"]["rollout_dtype"] = "float32"  # the run's K and U, another precision
    assert policy_key(float32) == "pinet@K=100,U=2"
    assert pinet_settings_line([evaluation("swingup", K=2000)]) is None
    assert pinet_settings_line([{"task": "circle", "cells": [],
                                 "source": {"kind": "expert", "policy": "expert"}}]) is None


def test_runs_that_read_the_reference_get_their_own_table(tmp_path):
    """An extension run (reference_preview > 0) never replaces the same policy's Table 1 cell."""
    from octoolbox_learn.experiments.report import extension_markdown

    def evaluation(name, rate, preview):
        run = tmp_path / name
        run.mkdir()
        (run / "policy.pt").write_bytes(b"")
        (run / "config.json").write_text(json.dumps({"policy": {"reference_preview": preview}}))
        cell = {"label": "x0+0.5", "success_rate": rate, "cost_mean": 7.0, "cost_std": 2.0}
        return {"task": "circle", "source": {"policy": "mpc-rnn", "run_dir": str(run)},
                "cells": [cell]}

    state_only, with_reference = evaluation("a", 25.0, 0), evaluation("b", 100.0, 1)
    cells, _ = collect([state_only, with_reference])  # the extension comes last
    assert cells[("circle", "x0+0.5", "mpc-rnn")]["success_rate"] == 0.25  # a fraction
    assert "25.0 / 7.0±2.0 (96 / 23±11)" in table_markdown(cells)
    extension = extension_markdown(cells)
    assert "| x0+0.5 | 100.0 / 7.0±2.0 (state only: 25.0 / 7.0±2.0) |" in extension
    assert "MPC-RNN + reference" in extension and "Quad fig-8" not in extension
    assert extension_markdown(collect([state_only])[0]) is None


def test_pinet_at_a_test_setting_gets_its_own_table_and_keeps_table_1(tmp_path):
    from octoolbox_learn.experiments.report import test_time_markdown, write_report

    def cell(label, rate, cost, trials):
        return {"label": label, "trials": trials, "success_rate": rate, "cost_mean": cost,
                "cost_std": 1.0}

    pinet = {"policy": "pinet", "K": None, "U": None}
    paper = {**pinet, "K": 2000, "U": 2}
    evaluations = [
        {"task": "circle", "source": pinet, "cells": [cell("baseline", 100.0, 14.0, 128),
                                                       cell("sigma+0.9", 99.2, 39.0, 128)]},
        {"task": "circle", "source": paper, "cells": [cell("sigma+0.9", 98.4, 30.0, 128)]},
        # fewer trials of the same cell, later on the command line: the 128 stay
        {"task": "circle", "source": {**paper, "rollout_dtype": "float32"},
         "cells": [cell("sigma+0.9", 100.0, 29.0, 32), cell("baseline", 100.0, 9.0, 32)]},
    ]
    cells, _ = collect(evaluations)
    assert cells[("circle", "sigma+0.9", "pinet")]["success_rate"] == pytest.approx(0.992)
    paper_setting = cells[("circle", "sigma+0.9", "pinet@K=2000,U=2")]
    assert paper_setting["success_rate"] == pytest.approx(0.984)  # fractions in memory
    text = test_time_markdown(cells)
    lines = text.splitlines()
    assert lines[0] == ("| task | params | PI-Net (Table 1) | PI-Net (K = 2000, U = 2) | trials | "
                        "paper PI-Net |")
    assert lines[2] == ("| Quad circle | baseline | 100.0 / 14±1 | 100.0 / 9.0±1.0 | 32, float32 | "
                        "100 / 55±16 |")
    assert lines[3] == "|  | sigma+0.9 | 99.2 / 39±1 | 98.4 / 30±1 | 128 | 100 / 47±13 |"
    assert len(lines) == 4  # rows only where a test-setting cell exists
    assert "100.0 / 14±1 (100 / 55±16)" in table_markdown(cells)
    report = write_report(evaluations, tmp_path).read_text()
    assert "## PI-Net at test-time settings of its own" in report
    assert lines[3] in report


# ---------------------------------------------------------------- marks, seeds, related runs
def _run(root, name, task, policy, seed=0, rates=None, **dagger):
    """A hand-made run folder: config.json (the keys the report reads), an empty policy.pt
    and an evaluation.json of the old percent format (no "format" key), 128 trials a cell;
    ``rates`` maps a label to its successes."""
    run = root / name
    run.mkdir(parents=True)
    config = {"plant": "quad" if task != "swingup" else "cartpole", "task": task,
              "seed": seed, "policy": {"name": policy},
              "expert": {"reference_timing": dagger.pop("timing", "clock")},
              "dagger": dagger}
    (run / "config.json").write_text(json.dumps(config))
    (run / "policy.pt").write_bytes(b"")
    cells = [{"label": label, "trials": 128, "successes": k, "success_rate": 100 * k / 128,
              "cost_mean": 5.0, "cost_std": 1.0} for label, k in (rates or {}).items()]
    (run / "evaluation.json").write_text(json.dumps(
        {"plant": "quadcopter", "task": task, "seed": 0, "trials": 128, "cells": cells,
         "source": {"kind": "policy", "policy": policy, "run_dir": str(run)}}))
    return run


BALL = {"collect_x0_offset": 0.5, "collect_x0_axes": "xyz", "collect_noise_std": 0.5}


def test_marks_follow_the_runs_training_data(tmp_path):
    """Ball of 0.5 m along xyz: the x0+0.5 sphere inside (†); 0.25 m along z: part (‡);
    collection noise under sigma+0.9 (§); the protocol's collection: no mark."""
    from octoolbox_learn.experiments.report import coverage_marks

    rows = {"x0+0.5": 128, "sigma+0.9": 128, "baseline": 128, "x0z+0.5": 128}
    runs = [_run(tmp_path / "runs", "a", "circle", "mpc-fnn", rates=rows, **BALL),
            _run(tmp_path / "runs", "b", "circle", "pinet", rates=rows, collect_x0_offset=0.25,
                 collect_x0_axes="z"),
            _run(tmp_path / "runs", "c", "circle", "fnn", rates=rows)]
    cells, _ = collect([load_evaluation(r) for r in runs])
    marks = {(label, policy): cells[("circle", label, policy)].get("marks", "")
             for label in rows for policy in ("mpc-fnn", "pinet", "fnn")}
    assert marks[("x0+0.5", "mpc-fnn")] == "†" and marks[("sigma+0.9", "mpc-fnn")] == "§"
    assert marks[("baseline", "mpc-fnn")] == "" and marks[("x0+0.5", "pinet")] == "‡"
    assert marks[("x0z+0.5", "pinet")] == "‡"  # along z, but 0.25 m of the test's 0.5
    assert coverage_marks({"dagger": {"collect_x0_offset": 0.5, "collect_x0_axes": "z"}},
                          "circle", "x0z+0.5") == "†"
    assert coverage_marks({"dagger": {"collect_x0_offset": 0.5, "collect_x0_axes": "xy"}},
                          "circle", "x0z+0.5") == ""  # no common axis
    assert all(m == "" for (label, policy), m in marks.items() if policy == "fnn")
    text = table_markdown(cells)
    assert ("| Quad circle | baseline | 100.0 / 5.0±1.0 (100 / 55±16) | *not run* (100 / 9±1) | "
            "100.0 / 5.0±1.0 (100 / 9±1) | *not run* (100 / 8±1) | 100.0 / 5.0±1.0 (100 / 8±0) |"
            ) in text
    assert "100.0 / 5.0±1.0† (100 / 21±12)" in text  # x0+0.5, MPC-FNN


def test_training_seeds_give_mean_and_range_and_counts(tmp_path):
    """Seed 0 (Table 1) 128/128, seed 1 124/128, seed 2 120/128 at circle baseline: mean
    (100 + 96.875 + 93.75) / 3 = 96.875, range 93.75-100; the paper's FNN is 100 there, so
    the row counts at or above the paper for seed 0 only."""
    from octoolbox_learn.experiments.report import (
        at_or_above_markdown,
        related_runs,
        seed_groups,
        write_report,
    )

    runs = [_run(tmp_path / "runs", "circle-fnn", "circle", "fnn",
                 rates={"baseline": 128, "sigma+0.9": 128})]
    _run(tmp_path / "seeds", "circle-fnn-s1", "circle", "fnn", seed=1,
         rates={"baseline": 124, "sigma+0.9": 128})
    evaluations = [load_evaluation(r) for r in runs]
    partial = seed_groups(evaluations, related_runs(evaluations))
    assert list(partial[("circle", "fnn")]) == [0, 1]
    cells, _ = collect(evaluations)
    assert "seeds 0,1 (of 3): 98.4 [96.9-100.0]" in table_markdown(cells, partial)
    _run(tmp_path / "seeds", "circle-fnn-s2", "circle", "fnn", seed=2,
         rates={"baseline": 120, "sigma+0.9": 128})
    seeds = seed_groups(evaluations, related_runs(evaluations))
    assert "100.0 / 5.0±1.0 (100 / 8±0); seeds 0-2: 96.9 [93.8-100.0]" in \
        table_markdown(cells, seeds)
    counts = at_or_above_markdown(cells, seeds)
    # two rows evaluated: baseline (paper 100) and sigma+0.9 (paper 79.7)
    assert "| FNN | 2 of 2 | 1 of 2 | 2 |" in counts
    report = write_report(evaluations, tmp_path / "out").read_text()
    assert "Quad circle FNN 0, 1, 2." in report and "## Rows at or above the paper" in report
    assert "![training seeds](training_seeds.png)" in report
    assert (tmp_path / "out" / "training_seeds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_seeds_figure_draws_each_seeds_rate_and_the_papers(tmp_path, monkeypatch):
    """The points of the training-seeds figure are the seeds' evaluation files' rates (128,
    124 and 120 of 128 at circle baseline: 100, 96.875, 93.75 %), their mean, and the paper's
    FNN value there (100 %); no figure without extra seeds."""
    from octoolbox_learn.experiments import report as rep

    runs = [_run(tmp_path / "runs", "circle-fnn", "circle", "fnn", rates={"baseline": 128})]
    evaluations = [load_evaluation(r) for r in runs]
    assert "training_seeds.png" not in rep.write_report(evaluations, tmp_path / "a").read_text()
    assert not (tmp_path / "a" / "training_seeds.png").exists()
    for seed, k in ((1, 124), (2, 120)):
        _run(tmp_path / "seeds", f"circle-fnn-s{seed}", "circle", "fnn", seed=seed,
             rates={"baseline": k})
    drawn = {}
    save = rep._save

    def keep(fig, path):
        drawn["lines"] = [line.get_ydata().tolist() for ax in fig.axes for line in ax.lines]
        return save(fig, path)

    monkeypatch.setattr(rep, "_save", keep)
    cells, _ = collect(evaluations)
    rep.plot_training_seeds(cells, rep.seed_groups(evaluations, rep.related_runs(evaluations)),
                            tmp_path / "b" / "seeds.png")
    assert (tmp_path / "b" / "seeds.png").exists()
    points = sorted(y[0] for y in drawn["lines"] if len(y) == 1)
    assert points == [93.75, 96.875, 100.0]
    bars = [y for y in drawn["lines"] if len(y) == 2]
    assert [96.875, 96.875] in bars and [100.0, 100.0] in bars


def test_seed_runs_that_cannot_be_a_seed_are_refused_by_name(tmp_path):
    from octoolbox_learn.experiments.report import related_runs, seed_groups

    evaluations = [load_evaluation(_run(tmp_path / "runs", "circle-fnn", "circle", "fnn",
                                        rates={"baseline": 128}))]
    bad = _run(tmp_path / "seeds", "circle-fnn-s0", "circle", "fnn", seed=0)
    with pytest.raises(ValueError, match=f"{bad}/config.json.*seed"):
        seed_groups(evaluations, related_runs(evaluations))
    (bad / "config.json").write_text(json.dumps({"task": "fig8", "seed": 1,
                                                 "policy": {"name": "fnn"}}))
    with pytest.raises(ValueError, match=f"{bad}/config.json.*no Table 1 run of task 'fig8'"):
        seed_groups(evaluations, related_runs(evaluations))


def test_same_options_and_uncovered_runs_are_laid_out_from_their_files(tmp_path):
    from octoolbox_learn.experiments.report import (
        counterparts_markdown,
        related_runs,
        same_options_markdown,
    )

    path_ball = {**BALL, "timing": "path"}
    runs = [_run(tmp_path / "runs", "circle-mpc-fnn", "circle", "mpc-fnn",
                 rates={"x0+0.5": 128}, **path_ball),
            _run(tmp_path / "runs", "circle-fnn", "circle", "fnn", rates={"x0+0.5": 64},
                 collect_noise_std=0.5)]
    _run(tmp_path / "same-options", "circle-fnn", "circle", "fnn", rates={"x0+0.5": 96},
         **path_ball)
    _run(tmp_path / "variants", "circle-mpc-fnn-no-offsets", "circle", "mpc-fnn",
         rates={"x0+0.5": 32}, collect_noise_std=0.5, timing="path")
    evaluations = [load_evaluation(r) for r in runs]
    related = related_runs(evaluations)
    cells, _ = collect(evaluations)
    same = same_options_markdown(cells, related, evaluations)
    # FNN, RNN with the options; FNN, RNN, PI-Net, MPC-RNN, MPC-FNN of Table 1
    assert ("|  | x0+0.5 | 75.0 / 5.0±1.0 | *not run* | 50.0 / 5.0±1.0 | *not run* | "
            "*not run* | *not run* | 100.0 / 5.0±1.0 |") in same
    assert "the training options of MPC-FNN" in same
    pure = counterparts_markdown(cells, related, evaluations)
    assert ("| Quad circle | x0+0.5 | MPC-FNN | 100.0 / 5.0±1.0† | 25.0 / 5.0±1.0 | "
            f"`{tmp_path / 'variants' / 'circle-mpc-fnn-no-offsets'}` | "
            "dagger.collect_x0_offset=0.0 |") in pure
    assert pure.count("\n") == 2  # one row: the same-options FNN is no counterpart


def test_quoted_tables_follow_the_report_and_the_rest_of_the_page_stays():
    from octoolbox_learn.experiments.report import quote_tables

    report = ("# Report\n\n| a | b |\n|---|---|\n| 1 | 2 |\n| 3 | 4 |\n\n"
              "| c | d |\n|---|---|\n| 5 | 6 |\n")
    page = ("Prose.\n\n| a | b |\n|---|---|\n| 1 | 0 |\n\nMore prose.\n\n"
            "| own | table |\n|---|---|\n| x | y |\n\n| c | d |\n|---|---|\n| 5 | 6 |\n")
    text, changed = quote_tables(page, report)
    assert changed == 1  # the stale a|b table; c|d was current
    assert text == page.replace("| 1 | 0 |", "| 1 | 2 |\n| 3 | 4 |")
    assert quote_tables(text, report) == (text, 0)


def test_report_command_updates_the_page_it_is_given(tmp_path):
    from pathlib import Path

    run = Path(__file__).parent.parent.parent / "results" / "reproduction" / "experts" / "swingup"
    first = CliRunner().invoke(main, ["report", str(run), "--out", str(tmp_path / "a")])
    assert first.exit_code == 0, first.output
    lines = (tmp_path / "a" / "report.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| task | params |"))
    stop = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    page = tmp_path / "page.md"
    page.write_text(f"Intro.\n\n{lines[start]}\n{lines[start + 1]}\n| stale | row |\n\nEnd.\n")
    result = CliRunner().invoke(main, ["report", str(run), "--out", str(tmp_path / "b"),
                                       "--page", str(page)])
    assert result.exit_code == 0, result.output
    assert "1 quoted table(s) updated" in result.output
    expected = "\n".join(["Intro.", "", *lines[start:stop], "", "End.", ""])
    assert page.read_text() == expected
