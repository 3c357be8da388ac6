"""What runs on the robot: a learned policy from the hardware's readings, in NumPy only.

:class:`OnboardController` (:mod:`metawalker.runtime.onboard`) runs a policy
file greedily or keeps learning on board; :mod:`metawalker.runtime.cexport`
writes the greedy controller as dependency-free C99. Importing this package
imports neither MuJoCo nor Numba (nor needs Gymnasium). See ``docs/runtime.md``.
"""

from metawalker.robot.logic import Readings
from metawalker.runtime.onboard import Command, OnboardController, StepMeasures

__all__ = ["Command", "OnboardController", "Readings", "StepMeasures"]
