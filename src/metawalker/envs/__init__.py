"""Meta as a Gymnasium environment (registered when ``metawalker`` is imported).

``gymnasium.make("metawalker/Meta-v0")`` (continuous hip torque) and
``gymnasium.make("metawalker/MetaDiscrete-v0")`` (the paper's 60 torques).
"""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "metawalker/Meta-v0"
DISCRETE_ENV_ID = "metawalker/MetaDiscrete-v0"


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="metawalker.envs.meta:MetaEnv")
    if DISCRETE_ENV_ID not in gym.registry:
        gym.register(
            id=DISCRETE_ENV_ID, entry_point="metawalker.envs.meta:MetaEnv", kwargs={"n_discrete": 60}
        )


__all__ = ["DISCRETE_ENV_ID", "ENV_ID", "register_envs"]
