"""Meta's own controller: PD control of the hip angle toward a flipping reference.

The prototype's controller (paper section II-B): the angle between the thighs is
PD-controlled toward a constant reference; when the swing foot's switch makes
contact the reference is inverted, pulling the new swing leg forward, and the
new swing knee's latch is released briefly. In stance/swing terms the reference
never changes sign: the swing leg is always pulled to ``reference_rad`` ahead of
the stance leg, and the Walker's heel-strike logic does the inverting and the
knee latches.

The prototype ran this law on its own electronics, not at the learner's rate:
by default :class:`PDController` runs inside the physics loop at
:data:`PD_RATE_HZ` (see ``docs/model.md``); ``rate_hz=None`` samples it once per
control step instead, like a learned controller. A passive hip spring is the
same law with no damping and a zero reference (:func:`hip_spring`).
"""

from __future__ import annotations

import math

import numpy as np

from metawalker.control.base import FixedController
from metawalker.control.gains import PD_RATE_HZ, PDGains
from metawalker.robot.logic import STANCE_THIGH, STANCE_THIGH_RATE, SWING_THIGH, SWING_THIGH_RATE
from metawalker.robot.params import META

__all__ = ["PD_RATE_HZ", "PDController", "PDGains", "ZeroController", "hip_spring"]


class PDController(FixedController):
    """Meta's PD hip controller, clipped to the motor's torque limit.

    :param gains: the PD gains and reference angle.
    :param torque_limit_nm: clip the output to +- this (N m) when sampled per
        control step; in the physics loop the Walker's motor limit clips it.
    :param rate_hz: run inside the physics loop at this rate (Hz; its period must
        be a whole number of physics steps); ``None`` with ``in_loop``: at every
        physics step.
    :param in_loop: ``False`` samples the law once per control step, like a
        learned controller (the rate is then the Walker's control rate).
    """

    name = "pd"

    def __init__(
        self,
        gains: PDGains | None = None,
        torque_limit_nm: float = META.hip_torque_limit_nm,
        rate_hz: float | None = PD_RATE_HZ,
        *,
        in_loop: bool = True,
    ) -> None:
        self.gains = gains if gains is not None else PDGains()
        self.torque_limit_nm = torque_limit_nm
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"PD rate must be a positive number of Hz, got {rate_hz}")
        self.rate_hz = rate_hz
        self.in_loop = in_loop

    @property
    def inner_pd(self) -> tuple[PDGains, float | None] | None:
        """The law and rate the Walker runs in its physics loop, or ``None`` (sampled per control step)."""
        return (self.gains, self.rate_hz) if self.in_loop else None

    def torque(self, obs: np.ndarray) -> float:
        """Hip torque (N m, positive swings the swing leg forward), sampled at the control step.

        When the controller runs in the physics loop the Walker ignores it.
        """
        lead = obs[STANCE_THIGH] - obs[SWING_THIGH]  # swing thigh's lead over the stance thigh (rad)
        lead_rate = obs[STANCE_THIGH_RATE] - obs[SWING_THIGH_RATE]
        return self.gains.torque(lead, lead_rate, self.torque_limit_nm)


class ZeroController(FixedController):
    """No hip torque at all: the robot as a purely passive walker."""

    name = "zero"

    def torque(self, obs: np.ndarray) -> float:
        """Always 0 N m."""
        return 0.0


def hip_spring(stiffness_nm_per_rad: float) -> PDController:
    """A passive hip spring on the inter-thigh angle (zero rest angle), applied at every physics step.

    It acts through the hip motor, so the Walker's motor limit caps its torque:
    build the Walker with a larger ``hip_torque_limit_nm`` to model a stiff spring.
    """
    if not stiffness_nm_per_rad >= 0:
        raise ValueError(f"spring stiffness must be >= 0 N m/rad, got {stiffness_nm_per_rad}")
    spring = PDController(PDGains(stiffness_nm_per_rad, 0.0, 0.0), rate_hz=None)
    spring.name = f"spring:{stiffness_nm_per_rad:g}"
    return spring
