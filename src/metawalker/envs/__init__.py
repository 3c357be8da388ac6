"""Meta as a Gymnasium environment (registered when ``metawalker`` is imported).

``gymnasium.make("metawalker/Meta-v1")`` (continuous hip torque) and
``gymnasium.make("metawalker/MetaDiscrete-v1")`` (the paper's 60 torques), on
today's physics and rewards. The v0 ids, the former model's (a 1 ms physics
step, a 10 ms contact, all motor work charged), are no longer registered:
Gymnasium refuses them as deprecated and names v1 (see ``MetaEnv``'s version
history).
"""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "metawalker/Meta-v1"
DISCRETE_ENV_ID = "metawalker/MetaDiscrete-v1"


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="metawalker.envs.meta:MetaEnv")
    if DISCRETE_ENV_ID not in gym.registry:
        gym.register(
            id=DISCRETE_ENV_ID, entry_point="metawalker.envs.meta:MetaEnv", kwargs={"n_discrete": 60}
        )


__all__ = ["DISCRETE_ENV_ID", "ENV_ID", "register_envs"]
