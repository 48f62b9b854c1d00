"""The ``rtl`` backend: the exported Verilog under Icarus, one decision per control step.

On construction the accelerator is exported from the image and compiled once
(:func:`armreflex.rtl.cosim.build`, cached under ``build/cosim``), and a
cocotb session (:mod:`armreflex.rtl.cosim_stream`) is started in a
background thread. Each :meth:`RTLBackend.decide` quantises the observation
and the interlock geometry with :mod:`armreflex.hw_model`, sends them down a
named pipe, and reads back the gated action words, the interlock status and
the cycle counter that the simulated hardware produced. The host computes
only the input quantisation (and, for diagnostics, the ungated actor output
``Decision.actor_dq_rad`` with hw_model).
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
from pathlib import Path

import numpy as np
from armreflex.hw_model import interlock as hwi
from armreflex.hw_model import mlp as hwm
from armreflex.hw_model.image import AcceleratorImage
from armreflex.sw.backends import Backend, Decision, SafetyInput

logger = logging.getLogger(__name__)

DEFAULT_LANES = 24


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
        from armreflex.rtl import cosim
        from armreflex.rtl.export import TOP_NAME

        self.lanes = lanes
        bdir = cosim.build(image, lanes)
        self._tmp = tempfile.TemporaryDirectory(prefix="armreflex-rtl-")
        req, resp = Path(self._tmp.name) / "req", Path(self._tmp.name) / "resp"
        os.mkfifo(req)
        os.mkfifo(resp)
        env = {"ARMREFLEX_RTL_REQ": str(req), "ARMREFLEX_RTL_RESP": str(resp),
               "ARMREFLEX_RTL_ACT_DIM": str(image.act_dim)}
        self._error: BaseException | None = None

        def serve() -> None:
            from cocotb_tools.runner import get_runner

            try:
                get_runner("icarus").test(
                    test_module="armreflex.rtl.cosim_stream", hdl_toplevel=TOP_NAME,
                    hdl_toplevel_lang="verilog", build_dir=bdir, test_dir=self._tmp.name,
                    extra_env=env, timescale=("1ns", "1ps"),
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

    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """Run one decision on the simulated hardware."""
        if self._pending:  # a watchdog timeout interrupted the last exchange
            raise RuntimeError("rtl backend: an interrupted decision left the session out of step")
        img = self.image
        x = hwm.quantize_input(img, np.asarray(obs, dtype=np.float64)[None])[0]
        s = hwi.quantize_positions(img, safety.spheres_m)
        o = hwi.quantize_positions(img, safety.obstacles_m)
        from armreflex.rtl.vectors import geometry_words

        geo = np.asarray(geometry_words(img, s, o, safety.valid), dtype="<i8")
        msg = np.concatenate([[len(x), len(geo)], x, geo]).astype("<i8")
        self._pending = True
        self._req.write(msg.tobytes())
        self._req.flush()
        n = 8 * (3 + img.act_dim)
        raw = self._resp.read(n)
        self._pending = False
        if len(raw) != n:
            raise RuntimeError(f"rtl backend: simulator stopped ({self._error or 'no reply'})")
        out = np.frombuffer(raw, dtype="<i8")
        status, cycles, action = int(out[0]), int(out[2]), out[3:].astype(np.int64)
        actor = hwm.dequantize_action(img, hwm.forward_int(img, x[None]))[0]
        self.decisions += 1
        return Decision(dq_rad=hwm.dequantize_action(img, action), status=status,
                        actor_dq_rad=actor, cycles=cycles, raw_int=action)

    def close(self) -> None:
        """End the cocotb session and wait for Icarus to exit."""
        try:
            self._req.write(np.asarray([-1, 0], dtype="<i8").tobytes())
            self._req.flush()
            self._req.close()
            self._resp.close()
        except OSError:
            pass
        self._thread.join(timeout=30)
        self._tmp.cleanup()
