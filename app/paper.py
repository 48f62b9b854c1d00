"""The paper's published figures and the bench's method labels, for side-by-side reporting.

Nothing here is measured: these are the numbers printed in the HRL-SAC-PPO
paper (its Tables 1-4 and the welding experiment), kept apart from the bench
code so that a reader can check them against the paper in one place.
"""

from __future__ import annotations

PAPER_TABLE1 = {  # static scene: success, path m, collision, energy kJ
    "astar-apf": (0.92, 2.67, 0.08, 1.48),
    "ddpg": (0.85, 2.81, 0.15, 1.62),
    "hrl": (1.00, 2.13, 0.00, 1.12),
}
PAPER_TABLE2 = {"astar-apf": (46.2, 127.0), "ddpg": (28.5, 65.0), "hrl": (11.3, 23.0)}
PAPER_TABLE3 = {  # dynamic scene: success, path m, collision
    "hrl": (0.98, 2.51, 0.01),
    "hrl-nolstm": (0.83, 2.87, 0.17),
    "hrl-fixed": (0.91, 2.73, 0.09),
    "sac-only": (0.76, 3.12, 0.24),
}
PAPER_TABLE4 = {
    "assembly": {"astar-apf": "●●○", "ddpg": "●●○", "hrl": "●●●"},
    "warehouse": {"astar-apf": "●○○", "ddpg": "●●○", "hrl": "●●●"},
    "narrow": {"astar-apf": "○○○", "ddpg": "●○○", "hrl": "●●●"},
}
PAPER_WELDING = {"success": 0.953, "path_m": 3.41, "path_std_m": 0.23, "max_acc": 0.87}

LABELS = {
    "apf": "prior only (APF step as the action)",
    "astar-apf": "A*+APF",
    "ompl": "OMPL RRT-Connect",
    "ddpg": "DDPG (end-to-end)",
    "hrl": "HRL-SAC-PPO",
    "hrl-nolstm": "HRL, no LSTM prediction",
    "hrl-fixed": "HRL, fixed-weight reward",
    "sac-only": "SAC only (single layer)",
    "hrl-nointerlock": "HRL, no interlock",
    "astar-attract": "A* + attraction only",
    "mpc": "MPC (LSTM prediction)",
    "mpc-cv": "MPC (constant velocity)",
    "mpc-oracle": "MPC oracle (true future; privileged)",
    "reflex": "reflex (distilled from the MPC)",
    "reflex-oracle": "reflex, distilled from the oracle",
    "reflex-nolstm": "reflex, no LSTM prediction",
    "reflex-goal": "reflex, goal only (no global layer)",
}


def rating(success_rate: float, collision_rate: float) -> str:
    """Map measured rates onto the paper's Table-4 marks.

    ●●● fully satisfied: success ≥ 95 % and collisions ≤ 2 %; ●●○ basic:
    success ≥ 80 %; ●○○ partial: success ≥ 50 %; ○○○ otherwise. The paper
    gives no definition; this one is ours.
    """
    if success_rate >= 0.95 and collision_rate <= 0.02:
        return "●●●"
    if success_rate >= 0.80:
        return "●●○"
    if success_rate >= 0.50:
        return "●○○"
    return "○○○"
