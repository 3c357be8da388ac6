"""Your own controller or learner, by reference: ``FILE.py:NAME`` or ``package.module:NAME``.

Anything with the :class:`~metawalker.task.episode.Controller` protocol runs
where Meta's PD and the learned policies run (``run_episode``, ``metawalker
simulate``, ``analyze``): a ``name``, ``reset(obs)``, ``torque(obs)`` (N m,
positive swinging the swing leg forward) and ``observe(reward, obs, outcome)``,
where a learner learns; ``inner_pd`` is optional (``None``: the torque is held
for the control step). ``obs`` is the stance/swing state in the robot logic's
layout (:data:`metawalker.robot.logic.STATE_LAYOUT`, rad and rad/s).
:func:`load_controller` imports ``NAME`` (a class or a factory) and calls it
without arguments. ``examples/own_controller.py`` is a worked example.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from metawalker.task.episode import Controller

REQUIRED = ("reset", "torque", "observe")
"""The methods a controller must have (the :class:`Controller` protocol)."""


def _module(where: str) -> object:
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise ValueError(f"{where}: no such Python file")
        spec = importlib.util.spec_from_file_location(f"metawalker_user_{path.stem}", path)
        if spec is None or spec.loader is None:
            raise ValueError(f"{where}: not a Python module")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # so that dataclasses defined in it work
        spec.loader.exec_module(module)
        return module
    try:
        return importlib.import_module(where)
    except ImportError as exc:
        raise ValueError(f"{where}: cannot import it ({exc})") from None


def load_controller(ref: str) -> Controller:
    """The controller that ``ref`` (``FILE.py:NAME`` or ``package.module:NAME``) names, made.

    ``NAME`` is called without arguments. Raises ``ValueError`` (one line) when
    the module or the name is missing or the object lacks the protocol's methods;
    errors raised by the user's own code propagate.
    """
    where, sep, name = ref.rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise ValueError(f"{ref!r}: name a controller as FILE.py:NAME or package.module:NAME")
    module = _module(where)
    factory = getattr(module, name, None)
    if not callable(factory):
        raise ValueError(f"{where} has no class or function {name!r}")
    controller = factory()
    missing = [m for m in REQUIRED if not callable(getattr(controller, m, None))]
    if missing:
        raise ValueError(
            f"{ref}: {type(controller).__name__} lacks {', '.join(missing)}: a controller has "
            "reset(obs), torque(obs) and observe(reward, obs, outcome)"
        )
    if not isinstance(getattr(controller, "name", None), str):
        raise ValueError(f"{ref}: {type(controller).__name__} needs a name (a str attribute)")
    return controller


__all__ = ["REQUIRED", "load_controller"]
