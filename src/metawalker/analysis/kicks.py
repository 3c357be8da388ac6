"""Floquet multipliers measured a second, independent way: kicks at mid-swing, least squares.

:func:`find_limit_cycle` places states on the heel-strike section and differences the
map. This module places nothing: the walker walks uninterrupted under its controller,
is kicked now and then, and the map is fitted to what it does. The Poincare section is
**mid-swing**, the instant the thighs pass each other (``hip_L - hip_R`` changes
sign), located between the two physics steps that bracket it by linear interpolation
(the control step containing it is replayed physics step by physics step, checked to
end in the same state bit for bit). Its coordinates (:data:`MIDSWING_COORDS`) are the
stance thigh angle, the swing knee and both ankle joint angles, the hip height, the
hip velocity and the rates of those angles and of the swing thigh, mirrored so that
"stance" is the standing leg.

A kick, at the end of the control step in which a mid-swing section falls, adds a random generalised velocity
that keeps the stance foot where it is and respects the bisecting hip and the stance
knee's latch (the null space of their Jacobians): it moves the state off the cycle
without pressing a foot into the stiff floor. The steps after each kick decay back to
the cycle; every pair of consecutive sections not straddling a kick is a sample of the
map. An affine map ``x_{k+1} = A x_k + b`` is fitted to all pairs by least squares in
the coordinates' principal subspace (the directions the contacts and latches hold
fixed carry only rounding, and are dropped), and the multipliers are the eigenvalues
of ``A``. On a smooth cycle they equal the heel-strike section's nonzero multipliers
(the maps between the two sections conjugate them).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from metawalker.analysis.gait import FAILURE_REASONS, SECTION_COORDS, StepFailedError, use_controller
from metawalker.sim import SimStatus
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker
from metawalker.task import Controller

MIDSWING_COORDS: tuple[str, ...] = (
    "stance_thigh_rad",
    "swing_knee_rad",
    "stance_ankle_rad",
    "swing_ankle_rad",
    "hip_height_m",
    *SECTION_COORDS[SECTION_COORDS.index("hip_vx_mps") : SECTION_COORDS.index("swing_ankle_rate_rps") + 1],
)
"""Coordinates of the mid-swing section (absolute thigh angles; rad, rad/s, m, m/s). The
swing thigh angle equals the stance thigh angle on the section and is not a coordinate."""

MIN_KICKS = 12
"""Fewest kicks :func:`floquet_by_kicks` fits a map to: with the default 4 sections per kick,
36 pairs for the 12 coordinates and the offset (fewer fit the noise)."""

BOOTSTRAP_RESAMPLES = 200
"""Bootstrap resamples of the kicks for the spread of the largest multiplier."""

SUBSPACE_TOLERANCE = 1e-3
"""Principal directions of the (standardised) section data whose singular value is below
this fraction of the largest are dropped from the fit."""


@dataclass
class KickedFloquet:
    """Floquet multipliers fitted to a kicked walk on the mid-swing section.

    :param multipliers: eigenvalues of the fitted map, largest modulus first.
    :param kicks: kicks applied.
    :param pairs: section pairs the map was fitted to.
    :param rank: dimension of the principal subspace the map was fitted in.
    :param fit_rms: RMS residual of the fit, in standardised units (the part of the
        data the affine map does not explain: event-timing noise and nonlinearity).
    :param max_multiplier_sd: standard deviation of the largest modulus over bootstrap
        resamples of the kicks (each kick's pairs drawn together).
    :param spread: largest RMS deviation of a section from the mean over the pairs,
        per coordinate (rad, rad/s, m, m/s), how far the kicks took the walk.
    :param kick_rps: RMS generalised-velocity size of a kick (rad/s and m/s mixed).
    :param physics_dt_s: the physics step (s).
    :param wall_s: wall-clock time (s).
    """

    multipliers: np.ndarray
    kicks: int
    pairs: int
    rank: int
    fit_rms: float
    max_multiplier_sd: float = math.nan
    spread: dict[str, float] = field(default_factory=dict)
    kick_rps: float = 0.0
    physics_dt_s: float = 0.0
    wall_s: float = 0.0

    @property
    def max_multiplier(self) -> float:
        """Largest modulus of the fitted multipliers."""
        return float(np.max(np.abs(self.multipliers))) if self.multipliers.size else math.nan

    def summary(self) -> dict:
        """A JSON-ready dict of the main numbers."""
        return {
            "section": "mid-swing",
            "max_multiplier": self.max_multiplier,
            "multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers],
            "kicks": self.kicks,
            "pairs": self.pairs,
            "rank": self.rank,
            "fit_rms": self.fit_rms,
            "max_multiplier_sd": self.max_multiplier_sd,
            "kick_rps": self.kick_rps,
            "wall_s": self.wall_s,
        }


class _MidSwing:
    """Mid-swing sections of a running walker, at physics-step resolution."""

    def __init__(self, walker: Walker) -> None:
        q, v = walker.qpos_address, walker.dof_address
        self.walker = walker
        self.qz, self.qp = q("root_z"), q("root_pitch")
        self.vx, self.vz, self.vp = v("root_x"), v("root_z"), v("root_pitch")
        self.qhip, self.qknee, self.qankle = ((q(f"{j}_L"), q(f"{j}_R")) for j in ("hip", "knee", "ankle"))
        self.vhip, self.vknee, self.vankle = ((v(f"{j}_L"), v(f"{j}_R")) for j in ("hip", "knee", "ankle"))
        self.foot = (walker.model.body("foot_L").id, walker.model.body("foot_R").id)

    def phase(self, qpos: np.ndarray) -> float:
        """``hip_L - hip_R`` (rad): zero when the thighs pass each other."""
        return float(qpos[self.qhip[0]] - qpos[self.qhip[1]])

    def reduce(self, qpos: np.ndarray, qvel: np.ndarray, stance: int) -> np.ndarray:
        """The section coordinates of a state, ``stance`` the standing leg."""
        sw = 1 - stance
        p, pv = qpos[self.qp], qvel[self.vp]
        return np.array(
            [
                p + qpos[self.qhip[stance]],
                qpos[self.qknee[sw]],
                qpos[self.qankle[stance]],
                qpos[self.qankle[sw]],
                qpos[self.qz] - self.walker.floor_height_at(0.0),
                qvel[self.vx],
                qvel[self.vz],
                pv + qvel[self.vhip[stance]],
                pv + qvel[self.vhip[sw]],
                qvel[self.vknee[sw]],
                qvel[self.vankle[stance]],
                qvel[self.vankle[sw]],
            ]
        )

    def kick_basis(self, stance: int) -> np.ndarray:
        """An orthonormal basis (columns) of the generalised velocities that keep the stance
        foot still (forward, up, pitch), the bisecting hip (``hip_L + hip_R`` rate 0) and
        the stance knee (rate 0)."""
        w = self.walker
        m, d = w.model, w.data
        nv = m.nv
        jacp, jacr = np.zeros((3, nv)), np.zeros((3, nv))
        mujoco.mj_jacBody(m, d, jacp, jacr, self.foot[stance])
        rows = [jacp[0], jacp[2], jacr[1], np.zeros(nv), np.zeros(nv)]
        rows[3][[self.vhip[0], self.vhip[1]]] = 1.0
        rows[4][self.vknee[stance]] = 1.0
        _, s, vt = np.linalg.svd(np.array(rows))
        rank = int(np.sum(s > 1e-9 * s[0]))
        return vt[rank:].T


def _replay(walker: Walker, motor_tau: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(qpos, qvel)`` now and after every physics step of one control step."""
    d = walker.data
    rows = [(d.qpos.copy(), d.qvel.copy())]
    walker.step_traced(motor_tau, lambda w: rows.append((w.data.qpos.copy(), w.data.qvel.copy())))
    return rows


def _walk_until_section(
    walker: Walker, controller: Controller, ms: _MidSwing, t_limit: float
) -> tuple[np.ndarray, int]:
    """Run control steps to the next mid-swing section; its coordinates and stance leg.

    The control step in which ``hip_L - hip_R`` changes sign is replayed physics step by
    physics step and the crossing interpolated linearly between the two that bracket it.
    """
    d = walker.data
    while True:
        if walker.time_s >= t_limit:
            raise StepFailedError("timeout", walker.time_s)
        before = walker.snapshot()
        phase0 = ms.phase(d.qpos)
        tau = float(controller.torque(walker.obs))
        motor_tau = walker.motor_torque(tau)
        res = walker.step(motor_tau)
        if res.status != SimStatus.RUNNING:
            raise StepFailedError(FAILURE_REASONS[res.status], walker.time_s)
        phase1 = ms.phase(d.qpos)
        if phase0 * phase1 > 0.0 or phase0 == 0.0:
            continue
        end_q, end_v = d.qpos.copy(), d.qvel.copy()
        walker.restore(before)
        rows = _replay(walker, motor_tau)
        if not (np.array_equal(d.qpos, end_q) and np.array_equal(d.qvel, end_v)):
            raise RuntimeError("replaying a control step did not reproduce it")
        ph = [ms.phase(r[0]) for r in rows]
        j = next(i for i in range(len(rows) - 1) if ph[i] * ph[i + 1] <= 0.0 and ph[i] != 0.0)
        s = ph[j] / (ph[j] - ph[j + 1])
        stance = 1 if walker.mirrored else 0
        xa = ms.reduce(rows[j][0], rows[j][1], stance)
        xb = ms.reduce(rows[j + 1][0], rows[j + 1][1], stance)
        return (1 - s) * xa + s * xb, stance


def _fit_multipliers(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, int, float]:
    """Eigenvalues (largest modulus first) of the affine map fitted to the pairs ``(x_k,
    y_k)`` in the principal subspace of ``x``, its rank and the fit's RMS residual
    (standardised units)."""
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale == 0.0] = 1.0
    xz, yz = (x - mean) / scale, (y - mean) / scale
    _, s, vt = np.linalg.svd(xz, full_matrices=False)
    rank = int(np.sum(s > SUBSPACE_TOLERANCE * s[0]))
    basis = vt[:rank].T
    px, py = xz @ basis, yz @ basis
    design = np.hstack([px, np.ones((len(px), 1))])
    coef, *_ = np.linalg.lstsq(design, py, rcond=None)
    fit = design @ coef - py
    mult = np.linalg.eigvals(coef[:rank].T)
    return mult[np.argsort(-np.abs(mult))], rank, float(np.sqrt(np.mean(fit**2)))


def floquet_by_kicks(
    walker: Walker,
    controller: Controller,
    *,
    kicks: int = 34,
    steps_per_kick: int = 4,
    kick_rps: float = 0.05,
    seed: int = 0,
    initial: InitialCondition = PAPER_INITIAL,
    warmup_steps: int = 20,
    max_step_s: float = 3.0,
) -> KickedFloquet:
    """Fit the Floquet multipliers of ``controller``'s gait to a kicked, uninterrupted walk.

    :param walker: the walker (terrain, control rate, physics, gait logic); its state is
        overwritten.
    :param controller: the hip controller, reset once at the start of the walk.
    :param kicks: kicks applied, one every ``steps_per_kick`` mid-swing sections (at least
        :data:`MIN_KICKS`).
    :param steps_per_kick: mid-swing sections between kicks (at least 2; each gives
        ``steps_per_kick - 1`` pairs of the map).
    :param kick_rps: RMS size of a kick's generalised velocity (rad/s, m/s).
    :param seed: seed of the kicks' random directions (one seed, one result).
    :param initial: where the walk starts.
    :param warmup_steps: mid-swing sections walked before the first kick.
    :param max_step_s: no mid-swing section within this time fails (s).
    :raises StepFailedError: the walk fell, blew up or stopped swinging.
    """
    if kicks < MIN_KICKS or steps_per_kick < 2:
        raise ValueError(f"at least {MIN_KICKS} kicks and two sections per kick are needed")
    if not (math.isfinite(kick_rps) and kick_rps > 0):
        raise ValueError(f"kick size must be a positive number of rad/s, got {kick_rps}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    ms = _MidSwing(walker)
    use_controller(walker, controller)
    walker.reset(initial)
    controller.reset(walker.obs)
    for _ in range(warmup_steps):
        _walk_until_section(walker, controller, ms, walker.time_s + max_step_s)
    xs, ys = [], []
    x, stance = _walk_until_section(walker, controller, ms, walker.time_s + max_step_s)
    for _ in range(kicks):
        # The last section of one kick's response is where the next kick is given.
        basis = ms.kick_basis(stance)
        dv = basis @ rng.standard_normal(basis.shape[1])
        walker.data.qvel[:] += dv * (kick_rps * math.sqrt(walker.model.nv) / np.linalg.norm(dv))
        prev = None
        for _ in range(steps_per_kick):
            x, stance = _walk_until_section(walker, controller, ms, walker.time_s + max_step_s)
            if prev is not None:
                xs.append(prev)
                ys.append(x)
            prev = x
    x_arr, y_arr = np.array(xs), np.array(ys)
    mult, rank, fit_rms = _fit_multipliers(x_arr, y_arr)
    per = steps_per_kick - 1
    boot = []
    for _ in range(BOOTSTRAP_RESAMPLES):
        pick = rng.integers(0, kicks, kicks)
        rows = (pick[:, None] * per + np.arange(per)).ravel()
        boot.append(float(np.max(np.abs(_fit_multipliers(x_arr[rows], y_arr[rows])[0]))))
    spread = dict(zip(MIDSWING_COORDS, map(float, x_arr.std(axis=0)), strict=True))
    return KickedFloquet(
        multipliers=mult,
        kicks=kicks,
        pairs=len(xs),
        rank=rank,
        fit_rms=fit_rms,
        max_multiplier_sd=float(np.std(boot)),
        spread=spread,
        kick_rps=kick_rps,
        physics_dt_s=walker.physics.physics_dt_s,
        wall_s=time.perf_counter() - t0,
    )
