"""Meta's own controller: PD control of the hip angle toward a flipping reference.

The prototype's controller (paper section II-B): the angle between the thighs is
PD-controlled toward a constant reference; when the swing foot's switch makes
contact the reference is inverted, pulling the new swing leg forward, and the
new swing knee's latch is released briefly. In stance/swing terms the reference
never changes sign: the swing leg is always pulled to ``reference_rad`` ahead of
the stance leg, and the Walker's heel-strike logic does the inverting and the
knee latches. The gains below were found by the grid search described in
``docs/model.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PDGains:
    """Gains of Meta's PD hip controller.

    :param kp_nm_per_rad: proportional gain on the inter-thigh angle (N m/rad).
    :param kd_nms_per_rad: derivative gain on its rate (N m s/rad).
    :param reference_rad: reference angle of the swing thigh ahead of the stance
        thigh (rad).
    """

    kp_nm_per_rad: float = 20.0
    kd_nms_per_rad: float = 3.0
    reference_rad: float = 0.6


class PDController:
    """Meta's PD hip controller, clipped to the motor's torque limit.

    :param gains: the PD gains and reference angle.
    :param torque_limit_nm: clip the output to +- this (N m).
    """

    name = "pd"

    def __init__(self, gains: PDGains | None = None, torque_limit_nm: float = 8.0) -> None:
        self.gains = gains if gains is not None else PDGains()
        self.torque_limit_nm = torque_limit_nm

    def reset(self) -> None:
        """The PD controller keeps no memory between episodes."""

    def torque(self, obs: np.ndarray) -> float:
        """Hip torque (N m, positive swings the swing leg forward)."""
        g = self.gains
        lead = obs[0] - obs[2]  # swing thigh's lead over the stance thigh (rad)
        lead_rate = obs[1] - obs[3]
        tau = g.kp_nm_per_rad * (g.reference_rad - lead) - g.kd_nms_per_rad * lead_rate
        limit = self.torque_limit_nm
        return limit if tau > limit else (-limit if tau < -limit else tau)
