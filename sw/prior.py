"""The prior-only floor: the APF joint step of the observation taken as the action.

:class:`PriorBackend` answers a decision with the observation's ``dq_hint``
field (the artificial-potential-field step,
:func:`armreflex.sw.apf.apf_step`, that the learned actor sees as an input),
gated by the same hardware interlock as the other backends. Inside the HRL
controller (the ``apf`` planner) it keeps everything else of the learned
system (the PPO waypoints, the Task's eq.-1 and stall advance, the interlock,
the watchdog), so the difference between ``apf`` and ``hrl`` is the learned
local actor alone: the floor every learned layer must beat.
"""

from __future__ import annotations

import numpy as np
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import SLOW_FRAC, Status
from armreflex.sw.backends import Backend, Decision, SafetyInput
from armreflex.sw.observation import FIELDS

HINT = FIELDS["dq_hint"].slice


class PriorBackend(Backend):
    """The APF step as the action, through the interlock gate (float arithmetic).

    Parameters
    ----------
    image : AcceleratorImage
        Supplies the interlock thresholds and the slow factor (its actor is unused).
    max_dq_rad : float
        The observation's normalisation of ``dq_hint`` (the observer's
        per-decision joint step bound), rad.
    """

    name = "prior"

    def __init__(self, image: AcceleratorImage, max_dq_rad: float = 0.1) -> None:
        super().__init__(image)
        self.max_dq_rad = float(max_dq_rad)

    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """The hint in rad, gated by the interlock status.

        An SSM image judges this very step (:meth:`SafetyInput.with_step
        <armreflex.sw.backends.SafetyInput.with_step>`): the observer's judged step is
        the same hint, so the floor's sphere velocities are computed once; the MPC, which
        puts its own step in the hint's place, is judged at its own step.
        """
        dq = np.asarray(obs, dtype=np.float64)[HINT] * self.max_dq_rad
        if self.image.ssm is not None and safety.step is not None:
            safety = safety.with_step(dq)
        status = self._interlock_status(safety)
        if status == Status.STOP:
            gated = np.zeros(6)
        elif status == Status.SLOW:
            gated = dq * (self.image.slow_factor / float(1 << SLOW_FRAC))
        else:
            gated = dq
        return Decision(dq_rad=gated, status=status, actor_dq_rad=dq)
