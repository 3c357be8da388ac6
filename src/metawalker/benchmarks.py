"""Throughput benchmarks: how close the walking and learning loops come to raw MuJoCo.

Each benchmark runs in one process pinned to one core. "Raw physics" is MuJoCo's
own ``mj_step`` in C on the same model, replaying states taken from a PD walk,
so that it sees the same contacts and constraints as the loop it is compared
with. Figures are simulated seconds per wall-clock second (real-time factor)
and physics steps per second.
"""

from __future__ import annotations

import os
import platform
import time
from typing import Any

import mujoco
import numpy as np

from metawalker.control.pd import PDController
from metawalker.sim import kernel
from metawalker.sim.walker import DEFAULT_CONTROL_HZ, Walker


def pin_to_one_core() -> int | None:
    """Pin this process to one CPU (Linux); returns the CPU or ``None`` if unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[-1]
    os.sched_setaffinity(0, {cpu})
    return cpu


def machine_info() -> dict[str, Any]:
    """CPU, Python and library versions, for the record next to a benchmark figure."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "compiled_kernel": kernel.COMPILED,
    }


def _walk_states(walker: Walker, seconds: float) -> tuple[list[np.ndarray], list[float]]:
    """States (full integration state) and motor torques along a PD walk."""
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    size = mujoco.mj_stateSize(walker.model, spec)
    pd = PDController()
    obs = walker.reset()
    states, torques = [], []
    n = round(seconds * walker.control_hz)
    for _ in range(n):
        tau = pd.torque(obs)
        motor = -tau if walker.mirrored else tau
        state = np.empty(size)
        mujoco.mj_getState(walker.model, walker.data, state, spec)
        states.append(state)
        torques.append(motor)
        if walker.step(motor).event is not None:
            obs = walker.reset()
    return states, torques


def raw_physics_rate(walker: Walker, seconds: float = 20.0, repeats: int = 3) -> float:
    """Physics steps per second of bare ``mj_step`` in C over the states of a PD walk."""
    states, torques = _walk_states(walker, seconds)
    m, d = walker.model, walker.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    n = walker.n_substeps
    best = 0.0
    for _ in range(repeats):
        elapsed = 0.0
        for state, tau in zip(states, torques, strict=True):
            mujoco.mj_setState(m, d, state, spec)
            d.ctrl[0] = tau
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, n)
            elapsed += time.perf_counter() - t0
        best = max(best, len(states) * n / elapsed)
    walker.reset()
    return best


def pd_walk_rate(walker: Walker, seconds: float = 20.0, repeats: int = 3) -> float:
    """Simulated seconds per wall second of a complete PD walk (controller in Python)."""
    pd = PDController()
    n = round(seconds * walker.control_hz)
    best = 0.0
    for _ in range(repeats):
        obs = walker.reset()
        t0 = time.perf_counter()
        for _ in range(n):
            if walker.step_symmetric(pd.torque(obs)).event is not None:
                obs = walker.reset()
        best = max(best, seconds / (time.perf_counter() - t0))
    return best


def bench_sim(control_hz: float = DEFAULT_CONTROL_HZ, seconds: float = 20.0) -> dict[str, Any]:
    """Raw ``mj_step`` throughput against a PD walk's real-time factor, one core."""
    cpu = pin_to_one_core()
    walker = Walker(control_hz=control_hz, timeout_s=None)
    pd_walk_rate(walker, 1.0, 1)  # compile and warm caches
    raw_steps = raw_physics_rate(walker, seconds)
    dt = walker.physics.physics_dt_s
    raw_rtf = raw_steps * dt
    pd_rtf = pd_walk_rate(walker, seconds)
    return {
        "benchmark": "sim",
        "control_hz": control_hz,
        "physics_dt_s": dt,
        "simulated_seconds": seconds,
        "raw_mj_step_per_s": raw_steps,
        "raw_real_time_factor": raw_rtf,
        "pd_walk_real_time_factor": pd_rtf,
        "ratio": pd_rtf / raw_rtf,
        "target_ratio": 0.9,
        "pinned_cpu": cpu,
        "machine": machine_info(),
    }
