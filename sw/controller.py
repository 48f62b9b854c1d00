"""The HRL controller (placeholder until the learned layers are wired in)."""

from __future__ import annotations


def shipped_models_present() -> bool:
    """True when the trained HRL models ship in models/."""
    return False


def make_learned_planner(name: str, backend: str = "float"):
    """Build a learned planner by name."""
    raise ValueError(f"planner {name!r} needs trained models in models/, which are not there yet")
