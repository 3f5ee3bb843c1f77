"""The paper's results table: its rows (algorithms), its columns (obstacle sets), its numbers.

Shared by the experiment (:mod:`sonar_env.experiments.paper`) and its figures
(:mod:`sonar_env.experiments.figures`), which therefore need not import each other.
"""

from __future__ import annotations

from typing import Any

ALGORITHMS = ("PINV-R", "TIKH-R", "OMP-R", "PINV-C", "TIKH-C", "OMP-C")
SETS = ("one", "two", "three")

#: The paper's numbers (section 4, Tables 1-2 and Figures 13-15), printed beside ours.
PAPER_RESULTS: dict[str, Any] = {
    "score": {
        "PINV-C": {"one": 25, "two": 20, "three": 8},
        "TIKH-C": {"one": 25, "two": 20, "three": 8},
        "OMP-C": {"one": 25, "two": 20, "three": 8},
    },
    "tp_fp": {
        "PINV-R": {"one": (84.0, 6.83), "two": (81.3, 7.97), "three": (83.3, 30.00)},
        "TIKH-R": {"one": (80.0, 7.17), "two": (79.2, 6.34), "three": (76.7, 24.55)},
        "OMP-R": {"one": (84.0, 4.50), "two": (75.0, 2.90), "three": (53.3, 4.55)},
        "PINV-C": {"one": (100.0, 0.0), "two": (91.7, 0.0), "three": (86.7, 0.0)},
        "TIKH-C": {"one": (100.0, 0.0), "two": (91.7, 0.0), "three": (86.7, 0.0)},
        "OMP-C": {"one": (100.0, 0.0), "two": (91.7, 0.0), "three": (86.7, 0.0)},
    },
    "thresholds": {
        "R": {"one": 0.30, "two": 0.20, "three": 0.15},
        "C": {"one": 0.70, "two": 0.45, "three": 0.50},
    },
    "lambda": {"R": 0.5626, "C": 0.3106},
    "novelty": {"R": 0.03, "C": 0.1},
}
