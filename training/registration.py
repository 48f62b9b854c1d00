"""The gymnasium ids of armreflex's envs, registered without importing the envs themselves.

``import armreflex.training`` calls :func:`register_envs`: the entry points are
strings, so registering loads neither torch nor pybullet; ``gym.make`` imports
:mod:`armreflex.training.envs` when an env is first made. ``import armreflex``
calls it too (gymnasium 1.x has no plugin loader).
"""

from __future__ import annotations

import gymnasium as gym

LOCAL_ENV_ID = "armreflex/LocalAvoid-v0"
GLOBAL_ENV_ID = "armreflex/GlobalPlan-v0"
END_TO_END_ENV_ID = "armreflex/EndToEnd-v0"
ENTRY_POINTS = {
    LOCAL_ENV_ID: "armreflex.training.envs:LocalAvoidEnv",
    GLOBAL_ENV_ID: "armreflex.training.envs:GlobalPlanEnv",
    END_TO_END_ENV_ID: "armreflex.training.envs:EndToEndEnv",
}


def register_envs() -> None:
    """Register the three envs with gymnasium (idempotent)."""
    for env_id, entry in ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)
