"""``armreflex demo``: one seeded episode, its metrics, a 3-D plot and a GIF.

The planner is the full HRL system unless another is asked for. When its
models are missing the demo says so and stops: it never switches planner.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from armreflex.app.evaluate import format_table
from armreflex.hw_model.image import AcceleratorImage
from armreflex.sim.metrics import aggregate
from armreflex.sim.render import plot_trajectory_png, render_gif
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import make_planner, run_episode

logger = logging.getLogger(__name__)

GIF_EVERY = 3  # decisions per GIF frame: 0.12 s, ≈ 8 frames per simulated second
DEFAULT_PLANNER = "hrl"
"""The demo's planner: the paper's full system."""


def board_time_line(image: AcceleratorImage, cycles: Sequence[int]) -> str:
    """The simulated decisions' time on the board build, compute and through the SPI link.

    The cycle counts are the simulated RTL's own; the link adds the bytes of
    one WRITE_REQUEST and one READ_RESULT at the board's maximum SCLK
    (:func:`armreflex.rtl.flow.board.latency_report`, docs/board.md).

    Parameters
    ----------
    image : AcceleratorImage
        The image the RTL ran (its shapes set the link's byte counts).
    cycles : sequence of int
        Accelerator cycles of each simulated decision.

    Returns
    -------
    str
        One line: mean cycles, compute time at the board clock, link time, end to end.
    """
    from armreflex.rtl.flow.board import DEFAULT_SYS_CLK_HZ, latency_report
    from armreflex.rtl.gateware.schedule import DEFAULT_LANES

    rep = latency_report(image, DEFAULT_LANES, DEFAULT_SYS_CLK_HZ)
    mean_cycles = float(np.mean(cycles))
    compute_us = mean_cycles / DEFAULT_SYS_CLK_HZ * 1e6
    return (f"on the ULX3S-25F build ({DEFAULT_SYS_CLK_HZ / 1e6:g} MHz, SPI at "
            f"{rep['sclk_mhz']:.7g} MHz): {mean_cycles:.0f} cycles = {compute_us:.3f} µs of "
            f"compute, {rep['link_us']:.2f} µs of link ({rep['request_bytes']} + "
            f"{rep['result_bytes']} bytes), {compute_us + rep['link_us']:.2f} µs end to end "
            "per decision")


def run_demo(
    scene: str = "dynamic",
    seed: int = 0,
    planner: str = DEFAULT_PLANNER,
    backend: str = "fixed",
    out: str | Path = "out",
) -> int:
    """Run the demo episode and write ``demo.png`` and ``demo.gif`` under ``out``.

    Parameters
    ----------
    scene : str
        Scene name or TOML path.
    seed : int
        Episode seed.
    planner : str
        Planner name (see :func:`~armreflex.sw.episode.make_planner`).
    backend : str
        Accelerator backend of the learned local layer.
    out : str or Path
        Output folder.

    Returns
    -------
    int
        Exit code (0).

    Raises
    ------
    ValueError
        An invalid scene, or a planner whose models are missing (before the episode runs).
    """
    out = Path(out)
    name = planner
    src = load_scene(scene)
    agent = make_planner(name, backend, realtime=True)  # the demo runs as on the robot
    out.mkdir(parents=True, exist_ok=True)
    label = name if name == "astar-apf" else f"{name} ({backend} backend)"
    if name != "astar-apf" and backend == "rtl":
        print("accelerator: the exported Verilog runs under Icarus (cocotb) in the loop")
    print(f"demo: {label} on scene '{src.name}', seed {seed}")
    world = World(WorldConfig())
    try:
        result = run_episode(world, agent, src, seed, frame_every=GIF_EVERY)
        dyn = world.dynamic_mask.copy()
    finally:
        world.close()
        close = getattr(agent, "close", None)
        if close is not None:
            close()
    m = result.metrics
    summary = {"episodes": 1, "aggregate": aggregate([m])}
    print(format_table({label: summary}, title=f"{src.name}, seed {seed}"))
    outcome = "reached the goal" if m.success else ("collided" if m.collision else "timed out")
    print(f"outcome: {outcome} after {m.episode_time_s:.2f} s ({m.n_decisions} decisions)")
    extra = getattr(agent, "describe", None)
    if extra is not None:
        print(extra())
    cycles = getattr(agent, "cycles", None)
    if backend == "rtl" and cycles:
        print(board_time_line(agent.image, cycles))
    png = plot_trajectory_png(
        out / "demo.png", result.ee_path, result.obstacle_paths, result.goal_pos,
        result.start_pos, src, title=f"{label}: {src.name}, seed {seed} ({outcome})",
        dynamic_mask=dyn,
    )
    gif = render_gif(out / "demo.gif", result.frames, title=f"{label}: {src.name}, seed {seed}",
                     times_s=result.frame_times_s)
    print(f"wrote {png} and {gif}")
    return 0

