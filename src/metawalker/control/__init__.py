"""Hip controllers: Meta's own PD controller and the runtime of saved policies."""

from metawalker.control.base import Controller
from metawalker.control.pd import PDController, PDGains

__all__ = ["Controller", "PDController", "PDGains"]
