"""Protocol trials of the cart-pole MPPI expert (acceptance numbers).

Runs the protocol's 128 trials (random cart position in [-5, 5] m and angle in
[0, 2 pi], 5 s at dt = 0.05 s) as one batch of MPPI experts, for the nominal
plant and for each perturbed simulated plant (the expert keeps the nominal
model), and prints success rate and mean +- std cost over successful trials.

    .venv/bin/python bench/mppi_trials.py --trials 128
    .venv/bin/python bench/mppi_trials.py --param cart_mass=1.2 --param pole_length=0.7
"""

from __future__ import annotations

import argparse
import json

from octoolbox.protocol.evaluation import evaluate_mppi
from octoolbox.protocol.experts import swingup_config
from octoolbox.protocol.tasks import make_task


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=None, help="K (default: the expert's)")
    parser.add_argument(
        "--param",
        action="append",
        default=None,
        help="NAME=VALUE of the simulated plant, one condition each (default: nominal, "
        "cart_mass=1.2, pole_length=0.7)",
    )
    parser.add_argument("--noise-std", type=float, default=0.0, help="applied-control noise [N]")
    parser.add_argument("--json", action="store_true", help="print one JSON line per condition")
    args = parser.parse_args(argv)
    conditions: list[dict[str, float] | None] = [None]
    for item in args.param or ["cart_mass=1.2", "pole_length=0.7"]:
        name, _, value = item.partition("=")
        conditions.append({name: float(value)})
    if args.param:
        conditions = conditions[1:]
    task = make_task("cartpole")
    samples = f", samples={args.samples}" if args.samples else ""
    print(f"MPPI expert: {swingup_config()}{samples}")
    for params in conditions:
        r = evaluate_mppi(
            task,
            trials=args.trials,
            seed=args.seed,
            params=params,
            noise_std=args.noise_std,
            samples=args.samples,
        )
        label = "nominal" if not params else ", ".join(f"{k}={v}" for k, v in params.items())
        summary = {
            "condition": label,
            "trials": args.trials,
            "success_rate": r["success_rate"],
            "cost_mean": r["cost_mean"],
            "cost_std": r["cost_std"],
            "cost_max": float(r["costs"].max()),
            "failures": r["failures"],
            "seconds": r["seconds"],
        }
        if args.json:
            print(json.dumps(summary))
        else:
            print(
                f"{label:<18} success {100 * r['success_rate']:5.1f} %  cost "
                f"{r['cost_mean']:.2f} +- {r['cost_std']:.2f}  (max {summary['cost_max']:.1f}, "
                f"{r['seconds']:.0f} s)",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
