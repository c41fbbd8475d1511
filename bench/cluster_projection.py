"""Project the paper preset's per-piece times from the committed quick-preset runs.

For every committed run (``results/reproduction/runs/TASK-POLICY``: ``config.json``,
``metrics.jsonl`` and ``evaluation.json``, measured on the 2-core development machine with
2 to 4 jobs sharing it) it takes the measured time per minibatch update (training seconds
over the updates the quick configuration made) and the measured rest of an iteration
(collection, validation, files), and projects the paper configuration
(``octoolbox_learn.presets.resolve(..., "paper")``: 23 iterations, more epochs, no update cap): the
dataset grows by the first iteration's samples every iteration, each iteration trains
``epochs * ceil(examples / batch)`` updates. Evaluations are taken as measured (the paper
preset evaluates the same trials). Then it schedules the pieces on ``N`` nodes, one piece
per node at a time, longest first (each run's training and evaluation as one chain), and
prints the wall times. Everything is one CPU core per piece; a GPU was not measured.

    python bench/cluster_projection.py --nodes 1 4 8 16
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "results" / "reproduction" / "runs"


def _examples(row: dict, iteration: int, episodes: int, recurrent: bool) -> int:
    return episodes * (iteration + 1) if recurrent else int(row["samples"])


def project(run: Path) -> dict:
    """Measured quick and projected paper hours of one run's training, its evaluation's."""
    from octoolbox_learn.config import resolve
    from octoolbox_learn.policies import policy_kind
    from octoolbox_learn.training import TrainConfig

    config = json.loads((run / "config.json").read_text())
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()
            if line.strip()]
    recurrent = policy_kind(config["policy"]["name"]) == "recurrent"
    episodes = config["dagger"]["episodes"]
    quick = TrainConfig(**config["train"])
    updates = 0
    for i, row in enumerate(rows):
        n = _examples(row, i, episodes, recurrent)
        updates += quick.epochs_for(n) * math.ceil(n / quick.batch_size)
    per_update = sum(r["train_seconds"] for r in rows) / updates
    rest = sum(r["seconds"] - r["train_seconds"] for r in rows) / len(rows)
    paper = resolve(config["plant"], config["task"], config["policy"]["name"], "paper")
    grow = _examples(rows[0], 0, episodes, recurrent)
    seconds = 0.0
    for i in range(paper.dagger.iterations):
        n = grow * (i + 1)
        seconds += rest + per_update * paper.train.epochs_for(n) * math.ceil(
            n / paper.train.batch_size)
    evaluation = json.loads((run / "evaluation.json").read_text()).get("seconds", 0.0)
    return {"name": run.name, "quick_h": sum(r["seconds"] for r in rows) / 3600,
            "per_update_ms": per_update * 1e3, "paper_h": seconds / 3600,
            "eval_h": evaluation / 3600}


def makespan(chains: list[float], nodes: int) -> float:
    """Wall time of ``chains`` on ``nodes`` machines, longest first to the least loaded."""
    loads = [0.0] * nodes
    for chain in sorted(chains, reverse=True):
        loads[loads.index(min(loads))] += chain
    return max(loads)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, nargs="+", default=[1, 4, 8, 16])
    args = parser.parse_args()
    rows = [project(run) for run in sorted(RUNS.iterdir()) if (run / "metrics.jsonl").exists()]
    experts = [json.loads(p.read_text()).get("seconds", 0.0) / 3600
               for p in sorted(RUNS.parent.glob("experts/*/evaluation.json"))]
    print(f"{'run':<16} {'quick [h]':>9} {'ms/update':>9} {'paper [h]':>9} {'eval [h]':>8}")
    for r in rows:
        print(f"{r['name']:<16} {r['quick_h']:9.2f} {r['per_update_ms']:9.1f} "
              f"{r['paper_h']:9.1f} {r['eval_h']:8.2f}")
    chains = [r["paper_h"] + r["eval_h"] for r in rows] + experts
    print(f"total {sum(chains):.0f} core-hours; longest piece {max(chains):.0f} h")
    for n in args.nodes:
        print(f"{n:>3} nodes: {makespan(chains, n):7.1f} h")


if __name__ == "__main__":
    main()
