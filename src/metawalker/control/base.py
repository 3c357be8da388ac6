"""What every hip controller looks like to the run loop."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Controller(Protocol):
    """A hip controller in stance/swing terms.

    ``torque`` receives the Walker's stance/swing state (see
    :attr:`metawalker.sim.Walker.obs`) once per control step and returns the hip
    torque in N m, positive swinging the swing leg forward; the Walker mirrors it
    onto the motor (:meth:`metawalker.sim.Walker.step_symmetric`).
    """

    name: str

    def reset(self) -> None:
        """Forget anything remembered from a previous episode."""

    def torque(self, obs: np.ndarray) -> float:
        """Hip torque (N m) for the stance/swing state ``obs``."""
        ...
