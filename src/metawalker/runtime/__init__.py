"""What runs on the robot: a learned policy from the hardware's readings, in NumPy only.

:class:`OnboardController` (:mod:`metawalker.runtime.onboard`) runs a policy
file greedily or keeps learning on board; :mod:`metawalker.runtime.cexport`
writes the greedy controller as dependency-free C99;
:mod:`metawalker.runtime.link` says what a hardware link must do
(:class:`RobotLink`) and runs the robot in the loop (:func:`run_loop`). Importing this package
imports neither MuJoCo nor Numba (nor needs Gymnasium). See ``docs/runtime.md``.
"""

from metawalker.robot.logic import Command, Readings
from metawalker.runtime.link import LoopReport, RobotLink, run_loop
from metawalker.runtime.onboard import OnboardController, StepMeasures

__all__ = ["Command", "LoopReport", "OnboardController", "Readings", "RobotLink", "StepMeasures", "run_loop"]
