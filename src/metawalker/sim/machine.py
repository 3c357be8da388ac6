"""The machine a figure was measured on: CPU, cores, library versions, compiled kernel or not."""

from __future__ import annotations

import os
import platform
from typing import Any

import mujoco
import numpy as np

from metawalker.sim import kernel


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what ``platform`` says)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def run_platform() -> dict[str, str]:
    """What one seed's bits can depend on beyond the code: the physics engine's, NumPy's and
    Numba's versions and the CPU (Numba compiles for the host CPU; see docs/experiments.md).
    Recorded in every run's summary, never in a run id."""
    import numba

    return {
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "cpu": cpu_name(),
    }


def machine_info() -> dict[str, Any]:
    """CPU, Python and library versions, for the record next to a benchmark figure."""
    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        **{k: v for k, v in run_platform().items() if k != "cpu"},
        "compiled_kernel": kernel.COMPILED,
    }
