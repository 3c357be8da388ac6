"""Gait analysis: limit cycles of the step-to-step map, Floquet multipliers, the gait sensitivity norm.

See ``docs/gait_analysis.md`` for the Poincare section, its coordinates and the formulas.
"""

from metawalker.analysis.gait import (
    ANALYSIS_PHYSICS_DT_S,
    SECTION_COORDS,
    GaitSensitivity,
    LimitCycle,
    SectionMap,
    StepFailedError,
    StepOutcome,
    find_limit_cycle,
    gait_sensitivity_norm,
    section_kind,
    set_slope,
    walk_section_states,
)
from metawalker.analysis.kicks import MIDSWING_COORDS, KickedFloquet, floquet_by_kicks

__all__ = [
    "ANALYSIS_PHYSICS_DT_S",
    "MIDSWING_COORDS",
    "SECTION_COORDS",
    "GaitSensitivity",
    "KickedFloquet",
    "LimitCycle",
    "SectionMap",
    "StepFailedError",
    "StepOutcome",
    "find_limit_cycle",
    "floquet_by_kicks",
    "gait_sensitivity_norm",
    "section_kind",
    "set_slope",
    "walk_section_states",
]
