"""The ``rtl`` backend: the exported Verilog under Icarus, one decision per control step.

On construction the accelerator is exported from the image and compiled once
(:func:`armreflex.rtl.harness.runner.build`, cached under the user cache), and
a cocotb session (:mod:`armreflex.rtl.harness.loop_bench`) is started in a
background thread. Each :meth:`RTLBackend.decide` builds the same wire
request as the fixed backend (:mod:`armreflex.hw_model.codec`), sends it down a
named pipe, and reads back the reply that the simulated hardware produced:
the gated action words, the interlock status and the cycle counter. The host
computes only the request (and, for diagnostics, the ungated actor output
``Decision.actor_dq_rad`` with hw_model).
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
from pathlib import Path

from armreflex.hw_model import codec
from armreflex.hw_model import mlp as hwm
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.sw.backends import Backend, Decision, SafetyInput

logger = logging.getLogger(__name__)


class RTLBackend(Backend):
    """The simulated accelerator in the loop.

    Parameters
    ----------
    image : AcceleratorImage
        The image built into the accelerator's memories.
    lanes : int
        MAC lanes of the exported design.
    """

    name = "rtl"

    def __init__(self, image: AcceleratorImage, lanes: int = DEFAULT_LANES) -> None:
        super().__init__(image)
        # deferred: Amaranth (the export elaborates the gateware) and cocotb (the runner)
        from armreflex.rtl.flow.export import TOP_NAME
        from armreflex.rtl.harness import runner

        self.lanes = lanes
        bdir = runner.build(image, lanes)
        self._tmp = tempfile.TemporaryDirectory(prefix="armreflex-rtl-")
        req, resp = Path(self._tmp.name) / "req", Path(self._tmp.name) / "resp"
        os.mkfifo(req)
        os.mkfifo(resp)
        env = {"ARMREFLEX_RTL_REQ": str(req), "ARMREFLEX_RTL_RESP": str(resp),
               "ARMREFLEX_RTL_ACT_DIM": str(image.act_dim),
               "ARMREFLEX_RTL_TIMEOUT_CYCLES": str(runner.timeout_cycles(image, lanes))}
        self._error: BaseException | None = None

        def serve() -> None:
            from cocotb_tools.runner import get_runner

            try:
                get_runner("icarus").test(
                    test_module="armreflex.rtl.harness.loop_bench", hdl_toplevel=TOP_NAME,
                    hdl_toplevel_lang="verilog", build_dir=bdir, test_dir=self._tmp.name,
                    extra_env=env, timescale=runner.TIMESCALE,
                    log_file=Path(self._tmp.name) / "sim.log")
            except BaseException as exc:  # reported by decide()/close()
                self._error = exc

        self._thread = threading.Thread(target=serve, name="icarus", daemon=True)
        self._thread.start()
        self._req = open(req, "wb")
        self._resp = open(resp, "rb")
        self.decisions = 0
        self._pending = False
        logger.info("rtl backend: Icarus session started (%d lanes, %s)", lanes, bdir)

    def decide(self, obs, safety: SafetyInput) -> Decision:
        """Run one decision on the simulated hardware."""
        if self._pending:  # a watchdog timeout interrupted the last exchange
            raise RuntimeError("rtl backend: an interrupted decision left the session out of step")
        img = self.image
        request = self.request(obs, safety)
        self._pending = True
        self._req.write(request.to_bytes())
        self._req.flush()
        n = codec.Reply.n_bytes(img.act_dim)
        raw = self._resp.read(n)
        self._pending = False
        if len(raw) != n:
            raise RuntimeError(f"rtl backend: simulator stopped ({self._error or 'no reply'})")
        reply = codec.Reply.from_bytes(raw, img.act_dim)
        actor = hwm.dequantize_action(img, hwm.forward_int(img, request.obs[None]))[0]
        self.decisions += 1
        return Decision(dq_rad=hwm.dequantize_action(img, reply.action), status=reply.status,
                        actor_dq_rad=actor, cycles=reply.cycles, raw_int=reply.action)

    def close(self) -> None:
        """End the cocotb session and wait for Icarus to exit."""
        try:
            self._req.write(codec.END_OF_SESSION)
            self._req.flush()
            self._req.close()
            self._resp.close()
        except OSError:
            pass
        self._thread.join(timeout=30)
        self._tmp.cleanup()
