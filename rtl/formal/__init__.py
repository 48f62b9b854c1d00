"""Formal properties of the accelerator: wrappers, SymbiYosys jobs and their runner.

:func:`run_formal` runs one registered job (:data:`JOBS`) with yowasp-sby and
Yices 2; ``tests/formal/test_formal.py`` runs them all.
"""

from armreflex.rtl.formal.properties import JOBS
from armreflex.rtl.formal.runner import (
    FormalError,
    FormalJob,
    FormalResult,
    run_formal,
    run_job,
    tools_available,
)

__all__ = ["JOBS", "FormalError", "FormalJob", "FormalResult", "run_formal", "run_job",
           "tools_available"]
