"""Running Meta: the Walker, its events and its measures."""

from metawalker.sim.walker import (
    DEFAULT_CONTROL_HZ,
    PAPER_INITIAL,
    GaitLogic,
    InitialCondition,
    StepResult,
    Walker,
    WalkerState,
    specific_cost_of_transport,
    steps_per_control,
)

__all__ = [
    "DEFAULT_CONTROL_HZ",
    "PAPER_INITIAL",
    "GaitLogic",
    "InitialCondition",
    "StepResult",
    "Walker",
    "WalkerState",
    "specific_cost_of_transport",
    "steps_per_control",
]
