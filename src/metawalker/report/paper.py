"""The numbers the paper reports, in one place (Schuitema et al. 2005)."""

from __future__ import annotations

TABLE_II = {
    # problem: (average speed m/s, maximum speed m/s, average CoT, minimum CoT), 50 seeds each
    "speed": (0.554, 0.582, 0.175, 0.120),
    "cot": (0.526, 0.549, 0.102, 0.078),
    "speed_cot": (0.540, 0.566, 0.121, 0.090),
}
"""Table II: average and best hip speed and cost of transport per optimization problem."""

PROBLEM_TITLES = {
    "walk": "walk",
    "cot": "efficient (CoT)",
    "speed": "fast (speed)",
    "speed_cot": "fast and efficient (speed and CoT)",
}
"""How the paper names each optimization problem (Fig. 5 legend, Table II columns)."""

SEEDS = 50
"""Learning episodes (random seeds) per problem in Fig. 5 and Table II."""

LEARNING_SPEED = "walking is found often under 30 minutes of simulation time, sometimes under 3 minutes"
"""Section III-E."""

COT_FAILURES = "CoT optimization failed to converge once in 50 runs"
"""Section III-I."""

ROBUSTNESS_CM = 1.0
"""Section III-J: learning copes with tile height differences up to 1.0 cm, slightly
better than the real robot with its PD controller."""

CONVERGENCE_HOURS = 15.0
"""Section III-I: runs of 15 simulated hours showed no performance drop."""
