"""Shared checks of the co-simulation tests."""

from __future__ import annotations

import numpy as np
import pytest


def _bit_exact(res) -> None:
    """RTL and hw_model agree word for word (action, status, min d²): equality, no tolerance."""
    for key in ("action", "status", "min_d2"):
        np.testing.assert_array_equal(res.got[key], res.want[key], err_msg=key)
    assert res.mismatched == 0


@pytest.fixture
def bit_exact():
    """The bit-exactness check of a :class:`armreflex.rtl.harness.runner.CosimResult`."""
    return _bit_exact
