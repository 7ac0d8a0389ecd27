"""What the paper reports, for comparison tables: Tables 3 and 4, and the controllers' names."""

from __future__ import annotations

# (peak error, RMSE) in N, Table 3 (random position disturbance) and Table 4 (step)
PAPER_TABLES: dict[str, dict[str, tuple[float, float]]] = {
    "random": {"pid_vf": (2435.7, 858.675), "backstepping": (2215.9, 654.325),
               "abc": (1995.6, 603.215), "nafbc": (1405.2, 445.389)},
    "step": {"pid_vf": (3952.3, 1160.837), "backstepping": (3743.8, 1070.723),
             "abc": (2914.6, 957.904), "nafbc": (2610.5, 909.292)},
}
LABELS = {"pid_vf": "PID + VF", "backstepping": "Backstepping", "abc": "ABC", "nafbc": "NAFBC"}
PAPER_ALGORITHMS = tuple(LABELS)  # the paper's four laws, in its order
