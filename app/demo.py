"""``armreflex demo``: the floor and the learned planner on one hard seed, side by side.

By default the demo runs the prior-only floor (``apf``, the controller with the
APF step as its action) and the full HRL planner on the same seeded episode of
``dynamic-fast``: four hands reach for the arm at 0.8–1.0 m/s while it crosses
the cell. It writes, under ``--out``:

- ``demo.gif``: both episodes, one panel each (640×480 per panel), from start
  to end at one frame every :func:`frame_every` decisions (12.5 frames per
  simulated second at the 40 ms decision period), played in real time. Each
  panel carries its planner, its clock and, once it ends, its outcome; the
  title and the colour legend sit on top. The interlock's status is drawn on
  the arm: amber discs for SLOW, magenta for STOP (the worst status of the
  decisions since the previous frame).
- ``demo.png``: the decisive frame, both panels at the moment of the smallest
  arm–obstacle clearance of either episode (at the default seed, the floor's
  collision). docs/demo.png is this file of ``armreflex demo`` at its
  defaults (``armreflex demo && cp out/demo.png docs/demo.png``).
- ``path_<planner>.png``: each episode's 3-D trajectory plot.

The showcase seed, :data:`DEFAULT_SEED` = 2241, lies outside the bench's
evaluation seeds (1000–1199) and far below the training seeds (≥ 1 000 000).
It was picked from the per-episode rows of
``armreflex eval --planner P --scene dynamic-fast --backend fixed --episodes N
--seed S --json F`` for P in {apf, hrl} and (N, S) = (40, 2000), (80, 2040),
(160, 2120), i.e. seeds 2000–2279. Both planners reach the goal on 229 of
those 280 seeds; the floor fails and ``hrl`` succeeds on 14. Of these, 2241
is the one where the floor is hit with its arm moving and ``hrl`` dodges for
longest with the interlock acting: the floor slows on 60 of 96 decisions and
is hit at 3.84 s; ``hrl`` lifts the arm away from the reaching hands (12
global plans, 21 SLOW decisions) and reaches the goal at 5.64 s. The seed
shows what the learned layer is for, not what it usually does.

The planner is the full HRL system unless another is asked for. When its
models are missing the demo says so and stops: it never switches planner.

``--decision-hz`` runs the loop at another rate (:mod:`armreflex.sim.rates`). A
learned planner runs only at the rate it was trained at (every shipped one: 25 Hz),
so an asked-for ``--planner hrl`` at 100 Hz is refused with one line. Without
``--planner``, at a rate the default planner was not trained at, the demo says so
and shows the floor at 25 Hz beside the floor at the asked rate (``--no-compare``:
the floor at that rate alone), which is what the faster loop buys the floor. The
panels share the GIF's clock: one frame every :func:`frame_every` decisions of the
slowest panel, the same simulated time in each.
The episodes run as on the robot (``realtime``: a decision that misses its
wall-clock deadline is held), so a heavily loaded machine can change them.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.app.evaluate import format_table
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import Status
from armreflex.sim.metrics import EpisodeMetrics, aggregate
from armreflex.sim.rates import DEFAULT_DECISION_HZ, decision_period_s
from armreflex.sim.render import (
    DEMO_CAMERA,
    DEMO_FRAME_SIZE,
    Camera,
    annotate,
    draw_interlock,
    label_panel,
    legend_for,
    plot_trajectory_png,
    project_spheres,
    render_frame,
    render_gif,
    side_by_side,
    write_png,
)
from armreflex.sim.scene import Scene, load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.controller import TrainedRateError
from armreflex.sw.episode import EpisodeResult, Planner, make_planner, run_episode
from armreflex.sw.planners import PlannerOptions

logger = logging.getLogger(__name__)

DEFAULT_PLANNER = "hrl"
"""The demo's planner: the paper's full system."""
FLOOR = "apf"
"""The prior-only floor, run beside the planner on the same seed."""
DEFAULT_SCENE = "dynamic-fast"
"""The demo's scene: hands reaching into the cell (module docstring)."""
DEFAULT_SEED = 2241
"""The showcase seed (module docstring says how it was picked)."""
MIN_FPS = 10.0
"""Fewest GIF frames per simulated second."""
HOLD_LAST_S = 1.5
"""How long the GIF's last frame stays up before it loops, s."""


def frame_every(decision_period_s: float, min_fps: float = MIN_FPS) -> int:
    """Decisions per GIF frame: the most that still gives ``min_fps`` frames per simulated second.

    Parameters
    ----------
    decision_period_s : float
        The world's decision period, s.
    min_fps : float
        Fewest frames per simulated second.

    Returns
    -------
    int
        At least 1.
    """
    if not (decision_period_s > 0 and min_fps > 0):
        raise ValueError(f"frame_every: decision_period_s={decision_period_s} and "
                         f"min_fps={min_fps} must be > 0")
    return max(1, math.floor(1.0 / (min_fps * decision_period_s) + 1e-9))


@dataclass
class Recording:
    """One episode's GIF panels and what each frame shows.

    Attributes
    ----------
    label : str
        The planner, as the panel names it.
    frames : list of ndarray (H, W, 3) uint8
        Rendered panels, the interlock already drawn on the arm.
    times_s : list of float
        Simulated time of each frame, s.
    statuses : list of str
        The worst interlock status since the previous frame (``OK`` for a
        planner without an interlock).
    clearances_m : list of float
        Smallest arm–obstacle clearance at each frame, m.
    """

    label: str
    frames: list[np.ndarray] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    clearances_m: list[float] = field(default_factory=list)


class FrameRecorder:
    """The episode loop's ``on_step`` hook: renders a panel every ``every`` decisions.

    The last state of the episode is always rendered, so that a collision
    or the arrival is on the last frame.

    Parameters
    ----------
    planner : Planner
        The planner that runs; its ``status_counts`` (per interlock status,
        as :class:`~armreflex.sw.controller.HRLController` keeps them), if
        it has them, give the status drawn on the arm.
    label : str
        The panel's planner label.
    every : int
        Decisions per frame.
    size : (int, int)
        Panel (width, height), px.
    camera : Camera
        Where the panel is seen from.
    """

    def __init__(self, planner: Planner, label: str, every: int,
                 size: tuple[int, int] = DEMO_FRAME_SIZE, camera: Camera = DEMO_CAMERA) -> None:
        self.planner, self.every, self.size, self.camera = planner, int(every), size, camera
        self.recording = Recording(label)
        self._seen = self._counts()
        self._worst = Status.OK

    def _counts(self) -> np.ndarray:
        counts = getattr(self.planner, "status_counts", None)
        return np.zeros(len(Status), np.int64) if counts is None else np.array(counts)

    def __call__(self, world: World) -> None:
        """Note the last decision's status; render when a frame is due."""
        counts = self._counts()
        fresh = np.flatnonzero(counts - self._seen)
        self._seen = counts
        if len(fresh):
            self._worst = max(self._worst, Status(int(fresh.max())))
        if world.n_decisions % self.every and not world.done:
            return
        w, h = self.size
        centres, radii = world.arm_spheres()
        xy, r = project_spheres(centres, radii, self.camera, w, h)
        rec = self.recording
        rec.frames.append(draw_interlock(render_frame(world, w, h, camera=self.camera), xy, r,
                                         self._worst.name))
        rec.times_s.append(float(world.time_s))
        rec.statuses.append(self._worst.name)
        rec.clearances_m.append(float(world.snapshot().min_clearance_m))
        self._worst = Status.OK


def outcome(m: EpisodeMetrics) -> str:
    """How an episode ended, in words."""
    if m.success:
        return "reached the goal"
    if m.collision:
        return "collided" + (" (arm moving)" if m.collision_arm_moving else " (arm stopped)")
    return "timed out"


def compose(recordings: Sequence[Recording], outcomes: Sequence[str]) -> list[np.ndarray]:
    """The GIF's frames: the panels side by side, labelled, each held on its last frame.

    Parameters
    ----------
    recordings : sequence of Recording
        One per panel, each with at least one frame.
    outcomes : sequence of str
        Each episode's outcome, written on its panel from its last frame on.

    Returns
    -------
    list of ndarray
        As many frames as the longest recording.
    """
    n = max(len(r.frames) for r in recordings)
    out = []
    for k in range(n):
        panels = []
        for rec, end in zip(recordings, outcomes, strict=True):
            j = min(k, len(rec.frames) - 1)
            label = rec.label + (f": {end} at {rec.times_s[j]:.2f} s"
                                 if j == len(rec.frames) - 1 else "")
            panels.append(label_panel(rec.frames[j], label, rec.times_s[j]))
        out.append(side_by_side(panels))
    return out


def decisive_index(recordings: Sequence[Recording]) -> int:
    """The frame of the smallest arm–obstacle clearance of any panel (a collision, if any)."""
    n = max(len(r.frames) for r in recordings)
    worst = [min(r.clearances_m[min(k, len(r.clearances_m) - 1)] for r in recordings)
             for k in range(n)]
    return int(np.argmin(worst))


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
    # deferred: the board flow pulls in Amaranth; only an rtl demo needs it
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


def _label(name: str, backend: str) -> str:
    if name == FLOOR:
        return f"{FLOOR} (floor)"
    return name if name in ("astar-apf", "astar-attract", "ompl") else f"{name} ({backend} backend)"


@dataclass(frozen=True)
class Panel:
    """One panel of the demo: a planner at a decision rate.

    Attributes
    ----------
    name : str
        The planner's name (:func:`~armreflex.sw.episode.make_planner`).
    decision_hz : int
        The loop's decision rate, Hz.
    """

    name: str
    decision_hz: int = DEFAULT_DECISION_HZ

    @property
    def period_s(self) -> float:
        """The decision period, s."""
        return decision_period_s(self.decision_hz)


def demo_panels(planner: str | None, compare: bool, decision_hz: int, backend: str = "fixed",
                interlock: str = "image", min_closing_speed_mps: float = 0.0
                ) -> tuple[list[Panel], list[Planner], str]:
    """The demo's panels and their planners (built to run as on the robot), and a note.

    Parameters
    ----------
    planner : str or None
        The planner asked for (None: :data:`DEFAULT_PLANNER`, or the floor where the
        default planner was not trained at ``decision_hz``).
    compare : bool
        Put the floor beside it.
    decision_hz : int
        The loop's decision rate, Hz.
    backend : str
        Accelerator backend of the learned local layer.
    interlock : {"image", "radii", "ssm"}
        The interlock every panel's image runs under (``--interlock``).
    min_closing_speed_mps : float
        SSM's closing-speed floor (the scene's), m/s.

    Returns
    -------
    panels : list of Panel
    agents : list of Planner
        One per panel, in order.
    note : str
        Empty, or why the default planner is not shown.

    Raises
    ------
    TrainedRateError
        ``planner`` (asked for) was not trained at ``decision_hz``.
    """
    name = planner or DEFAULT_PLANNER
    ilk = (interlock, min_closing_speed_mps)
    try:
        agent = _agent(name, backend, decision_hz, *ilk)
    except TrainedRateError as exc:
        if planner is not None:
            raise TrainedRateError(f"{exc} (the demo at {decision_hz} Hz: --planner {FLOOR} "
                                   "--no-compare)") from None
        panels = [Panel(FLOOR, DEFAULT_DECISION_HZ)] if compare else []
        panels.append(Panel(FLOOR, decision_hz))
        note = (f"{exc}: the demo shows the floor"
                + (f" at {DEFAULT_DECISION_HZ} Hz beside the floor" if compare else "")
                + f" at {decision_hz} Hz")
        return panels, [_agent(p.name, backend, p.decision_hz, *ilk) for p in panels], note
    if compare and name != FLOOR:
        return ([Panel(FLOOR, decision_hz), Panel(name, decision_hz)],
                [_agent(FLOOR, backend, decision_hz, *ilk), agent], "")
    return [Panel(name, decision_hz)], [agent], ""


def _agent(name: str, backend: str, decision_hz: int, interlock: str = "image",
           min_closing_speed_mps: float = 0.0) -> Planner:
    """A planner at ``decision_hz`` that holds late decisions, as on the robot."""
    return make_planner(name, backend, realtime=True,
                        options=_options(decision_hz, interlock, min_closing_speed_mps))


def _options(decision_hz: int, interlock: str = "image",
             min_closing_speed_mps: float = 0.0) -> PlannerOptions:
    return PlannerOptions(decision_period_s=decision_period_s(decision_hz), interlock=interlock,
                          min_closing_speed_mps=min_closing_speed_mps)


def _close(agent: Any) -> None:
    close = getattr(agent, "close", None)
    if close is not None:
        close()


def _run_one(agent: Planner, label: str, src: Scene, seed: int, every: int,
             period_s: float = 0.04) -> tuple[EpisodeResult, Recording, np.ndarray]:
    """One recorded episode at decisions of ``period_s``; the planner is closed afterwards."""
    world = World(WorldConfig(decision_period_s=period_s))
    recorder = FrameRecorder(agent, label, every)
    try:
        result = run_episode(world, agent, src, seed, on_step=recorder)
        dyn = world.dynamic_mask.copy()
    finally:
        world.close()
        _close(agent)
    return result, recorder.recording, dyn


def _report(agent: Any, label: str, result: EpisodeResult, backend: str) -> None:
    """Print one episode's outcome and what its controller did."""
    m = result.metrics
    print(f"{label}: {outcome(m)} after {m.episode_time_s:.2f} s ({m.n_decisions} decisions)")
    extra = getattr(agent, "describe", None)
    if extra is not None:
        print(f"  {extra()}")
    cycles = getattr(agent, "cycles", None)
    if backend == "rtl" and cycles:
        print(f"  {board_time_line(agent.image, cycles)}")


def run_demo(
    scene: str = DEFAULT_SCENE,
    seed: int = DEFAULT_SEED,
    planner: str | None = None,
    backend: str = "fixed",
    out: str | Path = "out",
    compare: bool = True,
    decision_hz: int | None = None,
    interlock: str = "image",
) -> int:
    """Run the demo's episodes and write ``demo.gif``, ``demo.png`` and the path plots.

    Parameters
    ----------
    scene : str
        Scene name or TOML path.
    seed : int
        Episode seed (the same for both panels).
    planner : str, optional
        Planner name (see :func:`~armreflex.sw.episode.make_planner`; default
        :data:`DEFAULT_PLANNER`, see :func:`demo_panels` at another rate).
    backend : str
        Accelerator backend of the learned local layer.
    out : str or Path
        Output folder.
    compare : bool
        Run the floor (:data:`FLOOR`) on the same seed beside ``planner``
        (nothing to compare when ``planner`` is the floor).
    decision_hz : int, optional
        The loop's decision rate, Hz (default: the scene's ``[world] decision_hz``,
        else 25).
    interlock : {"image", "radii", "ssm"}
        The interlock the planners' images run under (default: their own), with the
        scene's ``[interlock] min_closing_speed_mps``.

    Returns
    -------
    int
        Exit code (0).

    Raises
    ------
    ValueError
        An invalid scene, a planner whose models are missing, or a learned planner at a
        rate it was not trained at (:class:`~armreflex.sw.controller.TrainedRateError`),
        before any episode runs.
    """
    out = Path(out)
    src = load_scene(scene)
    hz = decision_hz or src.decision_hz or DEFAULT_DECISION_HZ
    panels, agents, note = demo_panels(planner, compare, hz, backend, interlock,
                                       src.min_closing_speed_mps)
    names = [p.name for p in panels]
    rated = any(p.decision_hz != DEFAULT_DECISION_HZ for p in panels)
    labels = [_label(p.name, backend) + (f" at {p.decision_hz} Hz" if rated else "")
              + (f" under {interlock}" if interlock != "image" else "") for p in panels]
    out.mkdir(parents=True, exist_ok=True)
    if names[-1] not in ("astar-apf", "astar-attract", "ompl") and backend == "rtl":
        print("accelerator: the exported Verilog runs under Icarus (cocotb) in the loop")
    if note:
        print(f"demo: {note}")
    print(f"demo: {' beside '.join(labels)} on scene '{src.name}', seed {seed}")
    # one GIF clock for every panel: frames as far apart as the slowest panel's
    slowest = max(p.period_s for p in panels)
    frame_period_s = slowest * frame_every(slowest)
    runs = [_run_one(a, lb, src, seed, round(frame_period_s / p.period_s), p.period_s)
            for a, lb, p in zip(agents, labels, panels, strict=True)]
    summaries = {lb: {"episodes": 1, "aggregate": aggregate([r.metrics])}
                 for lb, (r, _, _) in zip(labels, runs, strict=True)}
    print(format_table(summaries, title=f"{src.name}, seed {seed}"))
    for agent, lb, (result, _, _) in zip(agents, labels, runs, strict=True):
        _report(agent, lb, result, backend)
    stems = [p.name if names.count(p.name) == 1 else f"{p.name}_{p.decision_hz}hz"
             for p in panels]
    written = _write_outputs(out, src, seed, labels, stems, runs, frame_period_s)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _write_outputs(out: Path, src: Scene, seed: int, labels: Sequence[str],
                   stems: Sequence[str],
                   runs: Sequence[tuple[EpisodeResult, Recording, np.ndarray]],
                   frame_period_s: float) -> list[Path]:
    """The GIF, the decisive still and one trajectory plot per episode."""
    recordings = [rec for _, rec, _ in runs]
    ends = [outcome(r.metrics) for r, _, _ in runs]
    title = f"{' vs '.join(labels)}: {src.name}, seed {seed}"
    frames = compose(recordings, ends)
    legend = legend_for(static_obstacles=bool(src.static), interlock=True)
    gif = render_gif(out / "demo.gif", frames, fps=1.0 / frame_period_s, title=title,
                     legend=legend, hold_last_s=HOLD_LAST_S)
    k = decisive_index(recordings)
    png = write_png(out / "demo.png", annotate(frames[k], title, legend=legend))
    paths = []
    for stem, lb, (result, _, dyn), end in zip(stems, labels, runs, ends, strict=True):
        paths.append(plot_trajectory_png(
            out / f"path_{stem}.png", result.ee_path, result.obstacle_paths, result.goal_pos,
            result.start_pos, src, title=f"{lb}: {src.name}, seed {seed} ({end})",
            dynamic_mask=dyn,
        ))
    logger.debug("demo: %d GIF frames, decisive frame %d", len(frames), k)
    return [gif, png, *paths]
