"""The README's library example runs as written; the presets table of docs/reproduction.md is
octoolbox_learn.config.PRESET_ENTRIES, each line with a reason the history has."""

import re
from pathlib import Path


def test_readme_python_example_runs(tmp_path, monkeypatch):
    text = (Path(__file__).parent.parent / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert (tmp_path / "cartpole_lqr.png").exists()
    traj = namespace["traj"]
    assert abs(traj.states[-1, 1]) < 1e-3  # the LQR holds the heavier cart's pole upright


def _slug(title: str) -> str:
    """The anchor myst gives a heading (``myst_heading_anchors``)."""
    return re.sub(r"[^\w\- ]", "", title.strip().lower()).replace(" ", "-")


def test_every_preset_entry_is_a_line_of_the_presets_table_with_its_reason():
    from octoolbox_learn.config import PRESET_ENTRIES

    docs = Path(__file__).parent.parent / "docs"
    text = (docs / "reproduction.md").read_text()
    history = (docs / "reproduction" / "history.md").read_text()
    headings = {_slug(h) for h in re.findall(r"^#{2,3} (.+)$", history, flags=re.M)}
    section = text.split("## The presets\n", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in section.splitlines() if r.startswith("| ") and "---" not in r][1:]
    assert len(rows) == len(PRESET_ENTRIES), "regenerate the table of *The presets*"
    for row, entry in zip(rows, PRESET_ENTRIES, strict=True):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[0] == ", ".join(entry.presets), row
        assert cells[1] == (", ".join(entry.policies) if entry.policies else "all"), row
        assert cells[2] == (", ".join(entry.tasks) if entry.tasks else "all"), row
        assert all(f"`{field}=" in cells[3] for field in entry.values), row
        assert cells[4] == f"[{entry.why}](reproduction/history.md#{_slug(entry.why)})", row
        assert _slug(entry.why) in headings, f"no section {entry.why!r} in the history"
