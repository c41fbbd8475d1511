"""The paper's published numbers (Table 1 and the two sweep figures).

Transcribed from ``docs/protocol.md`` (Pereira et al. 2018, Table 1):
per task and perturbation, per policy, ``(success %, cost mean, cost std)``;
the cost is ``None`` where no trial succeeded.
"""

from __future__ import annotations

POLICIES = ("pinet", "mpc-rnn", "mpc-fnn", "rnn", "fnn", "expert")
POLICY_TITLES = {"pinet": "PI-Net", "mpc-rnn": "MPC-RNN", "mpc-fnn": "MPC-FNN", "rnn": "RNN",
                 "fnn": "FNN", "expert": "Expert"}
TASK_TITLES = {"circle": "Quad circle", "fig8": "Quad fig-8", "swingup": "Cart-pole"}
PERTURBATIONS = {
    "circle": ("baseline", "sigma+0.9", "x0+0.5", "l/2", "m+0.3"),
    "fig8": ("baseline", "sigma+0.9", "x0+0.5", "l/2", "m+0.3"),
    "swingup": ("baseline", "sigma+0.9", "M+0.2", "l+0.2"),
}

Cell = tuple[float, float | None, float | None]

_ROWS = """
circle baseline  100 55 16 | 100 9 1 | 100 9 1 | 100 8 1 | 100 8 0 | 100 8 0
circle sigma+0.9 100 47 13 | 100 13 3 | 100 12 2 | 96.9 12 2 | 79.7 10 2 | 100 9 0
circle x0+0.5    60.9 59 15 | 96.0 23 11 | 100 21 12 | 89.8 20 9 | 50.0 10 2 | 100 9 0
circle l/2       99.2 46 12 | 100 9 1 | 100 9 1 | 89.8 8 1 | 93.0 89 3 | 100 6 0
circle m+0.3     99.2 41 5 | 74.2 38 5 | 40 72 14 | 0 - - | 0 - - | 100 22 0
fig8 baseline    100 10 1 | 100 8 1 | 100 9 5 | 100 9 1 | 100 9 1 | 100 8 0
fig8 sigma+0.9   96.7 13 7 | 92.2 13 5 | 93.8 23 20 | 100 9 1 | 7.8 38 25 | 100 8 0
fig8 x0+0.5      66.0 12 2 | 100 13 6 | 93.0 16 10 | 93.8 15 11 | 14.0 10 4 | 100 9 0
fig8 l/2         100 9 1 | 100 9 2 | 98 9 1 | 100 10 1 | 86.7 9 0 | 100 6 0
fig8 m+0.3       97.5 39 3 | 14.8 37 21 | 68.8 83 8 | 0 - - | 0 - - | 100 22 0
swingup baseline  92.1 13 18 | 81.8 16 19 | 99.0 1 2 | 99.0 6 4 | 92.8 4 7 | 100 1 1
swingup sigma+0.9 78.1 38 23 | 65.8 48 24 | 88.5 41 24 | 77.0 45 24 | 76.8 42 25 | 99.2 4 3
swingup M+0.2     92.2 16 20 | 26.8 39 29 | 71.5 10 15 | 51.8 32 26 | 35.4 12 17 | 99.8 6 6
swingup l+0.2     90.6 15 18 | 12.7 41 28 | 47.5 7 10 | 33.0 13 20 | 11.7 9 15 | 100 3 4
"""


def _parse_table(text: str) -> dict[tuple[str, str], dict[str, Cell]]:
    table: dict[tuple[str, str], dict[str, Cell]] = {}
    for line in text.strip().splitlines():
        head, *rest = line.split("|")
        task, pert, *first = head.split()
        cells = [first] + [part.split() for part in rest]
        row = {}
        for policy, (rate, mean, std) in zip(POLICIES, cells, strict=True):
            row[policy] = (float(rate), None if mean == "-" else float(mean),
                           None if std == "-" else float(std))
        table[(task, pert)] = row
    return table


TABLE1 = _parse_table(_ROWS)

_RNN_MASS = [100, 100] + [0] * 9
_FNN_MASS = [100, 22.7] + [0] * 9
SWEEPS = {
    ("fig8", "mass"): {
        "values": [round(1.0 + 0.05 * i, 2) for i in range(11)],
        "pinet": [100, 100, 100, 100, 100, 100, 100, 97.7, 95.3, 98.4, 96.9],
        "mpc-rnn": [100, 100, 100, 100, 71.9, 47.7, 14.8, 9.4, 0, 0, 0],
        "mpc-fnn": [100, 93.0, 94.5, 83.6, 83.6, 67.1, 56.3, 59.4, 57.8, 46.9, 43.8],
        "rnn": _RNN_MASS,
        "fnn": _FNN_MASS,
    },
    ("swingup", "pole_length"): {
        "values": [round(0.3 + 0.05 * i, 2) for i in range(11)],
        "pinet": [92.2, 89.1, 89.1, 95.3, 87.5, 85.9, 93.8, 90.6, 90.6, 89.1, 95.3],
        "mpc-rnn": [82.8, 78.9, 42.2, 24.2, 10.2, 1.6, 0.8, 0.8, 0, 0, 0],
        "mpc-fnn": [99.2, 98.4, 86.7, 67.2, 43.8, 18.0, 12.5, 10.2, 4.7, 0, 0],
        "rnn": [99.2, 95.3, 84.4, 46.1, 35.2, 15.6, 1.6, 0, 0, 0, 0],
        "fnn": [91.4, 80.5, 47.7, 17.2, 16.4, 14.1, 11.7, 9.4, 1.6, 0, 0],
    },
}
