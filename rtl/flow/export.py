"""Verilog export of the accelerator top."""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

from amaranth.back import verilog
from armreflex.common.files import write_atomic
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.rtl.gateware.top import Accelerator

log = logging.getLogger(__name__)
TOP_NAME = "armreflex_accel"


_KICK = re.compile(r"^(\s*)reg (\\\$auto\$verilog_backend\S*)\s+= 0;$", re.MULTILINE)


def verilog_text(
    image: AcceleratorImage, lanes: int, init_weights: bool = True, for_icarus: bool = False
) -> str:
    """Verilog source of :class:`Accelerator` for ``image`` on ``lanes`` lanes.

    Parameters
    ----------
    image : AcceleratorImage
        The actor.
    lanes : int
        MAC lanes.
    init_weights : bool
        Initialise the memories from ``image``.
    for_icarus : bool
        Toggle Yosys' start-up trigger registers at 1 ps. Icarus in
        ``-g2012`` mode applies declaration initialisers without an event, so
        the ``always @*`` blocks would otherwise stay X until an input changes.
    """
    top = Accelerator(image, lanes, init_weights=init_weights)
    text = verilog.convert(top, name=TOP_NAME, emit_src=False)
    if for_icarus:
        text = _KICK.sub(lambda mo: f"{mo.group(0)}\n{mo.group(1)}initial #1 {mo.group(2)} = 1;",
                         text)
    return text


def export_verilog(image: AcceleratorImage, out_dir: str | os.PathLike,
                   lanes: int = DEFAULT_LANES) -> Path:
    """Write ``armreflex_accel.v`` (memories initialised from ``image``) atomically.

    Parameters
    ----------
    image : AcceleratorImage
        The actor and interlock parameters.
    out_dir : path-like
        Destination folder (created).
    lanes : int
        MAC lanes (default :data:`~armreflex.rtl.gateware.schedule.DEFAULT_LANES`).

    Returns
    -------
    Path
        The written Verilog file.
    """
    path = Path(out_dir) / f"{TOP_NAME}.v"
    text = verilog_text(image, lanes)
    write_atomic(path, text)
    log.info("wrote %s (%d lanes, %d bytes)", path, lanes, len(text))
    return path
