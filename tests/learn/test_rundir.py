"""The run directory: which directories a run may use, and resuming from older configs."""

from __future__ import annotations

import dataclasses
import json

import pytest

from octoolbox_learn.config import resolve
from octoolbox_learn.rundir import RunDir, RunDirError, config_diff

CONFIG = resolve("cartpole", "swingup", "fnn", overrides={"dagger.iterations": 2,
                                                          "train.epochs": 1, "dagger.episodes": 2,
                                                          "expert.name": "lqr"})


def _saved(tmp_path, edit=None):
    """A directory holding a run whose config.json is CONFIG's, edited by ``edit(dict)``."""
    d = CONFIG.to_dict()
    if edit is not None:
        edit(d)
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text(json.dumps(d))
    return out


def test_config_diff_lists_each_differing_leaf():
    saved = {"a": 1, "b": {"c": [1, 2], "d": "x"}, "gone": 3}
    wanted = {"a": 1, "b": {"c": (1, 2), "d": "y"}, "new": None, "gone": 3}
    # the list [1, 2] equals the tuple (1, 2) (JSON has no tuples); "new" is None on both sides
    assert config_diff(saved, wanted) == ["b.d: run dir has 'x', requested 'y'"]
    assert config_diff({"k": 1}, {"k": 2, "m": 5}) == [
        "k: run dir has 1, requested 2", "m: run dir has None, requested 5"]


def test_a_directory_with_many_foreign_files_lists_five(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    for name in "abcdefg":
        (out / f"{name}.txt").write_text("")
    with pytest.raises(RunDirError, match=r"\(a.txt, b.txt, c.txt, d.txt, e.txt, \.\.\.\); "
                                          r"choose a new or empty --out"):
        RunDir(out).open(CONFIG, resume=False)
    RunDir(tmp_path / "new" / "deeper").open(CONFIG, resume=False)  # a new directory is made
    assert json.loads((tmp_path / "new" / "deeper" / "config.json").read_text()) == json.loads(
        json.dumps(CONFIG.to_dict()))


def test_resume_lists_every_difference_but_the_device(tmp_path):
    def edit(d):
        d["device"] = "cuda"
        d["seed"] = 3
        d["train"]["epochs"] = 7

    out = _saved(tmp_path, edit)
    with pytest.raises(RunDirError) as info:
        RunDir(out).open(CONFIG, resume=True)
    lines = str(info.value).splitlines()
    assert lines[0] == (f"cannot resume {str(out)!r}: its configuration differs from the "
                        f"requested one:")
    assert lines[1:] == ["  seed: run dir has 3, requested 0",
                         "  train.epochs: run dir has 7, requested 1"]


def test_options_added_since_a_run_started_take_their_defaults(tmp_path):
    # a config.json written before DaggerConfig.collect_x0_offset existed
    out = _saved(tmp_path, lambda d: d["dagger"].pop("collect_x0_offset"))
    RunDir(out).open(CONFIG, resume=True)  # default 0.0 is what the run did
    offset = dataclasses.replace(CONFIG, dagger=dataclasses.replace(CONFIG.dagger,
                                                                    collect_x0_offset=0.5))
    with pytest.raises(RunDirError, match="collect_x0_offset: run dir has 0.0, requested 0.5"):
        RunDir(out).open(offset, resume=True)


def test_a_damaged_config_is_named(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text('{"plant": "cartpole",\n')
    with pytest.raises(ValueError, match=r"config.json' is damaged or not a JSON file"):
        RunDir(out).open(CONFIG, resume=True)
