"""armreflex: a hierarchical RL planner for a UR5 arm among moving obstacles, with an FPGA
accelerator for its local layer.

``import armreflex`` does what ``import panda_gym`` does: it registers the
gymnasium envs and gives the version. The envs are registered with string entry
points (:mod:`armreflex.training.registration`), so this imports neither torch
nor PyBullet; ``gym.make`` loads the env module when an env is first made::

    import gymnasium as gym
    import armreflex

    env = gym.make("armreflex/LocalAvoid-v0", config={"scenes": ["dynamic"]})

The packages live in the repository's top-level folders (``sim/``, ``sw/``,
``training/``, ...), mapped under this root by ``pyproject.toml``; this folder
holds only the root's ``__init__``.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from armreflex.training.registration import (
    END_TO_END_ENV_ID,
    GLOBAL_ENV_ID,
    LOCAL_ENV_ID,
    register_envs,
)

__all__ = ["END_TO_END_ENV_ID", "GLOBAL_ENV_ID", "LOCAL_ENV_ID", "__version__"]

try:
    __version__: str = version("armreflex")
    """The distribution's version (``pyproject.toml``'s ``project.version``)."""
except PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"

register_envs()
