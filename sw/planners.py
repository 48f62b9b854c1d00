"""Planners by name: the registry behind :func:`make_planner`, and the options they take.

Every planner that the CLI, the evaluation, the bench and the demo run is built here by
name. The shipped planners are registered below (:data:`PLANNERS`). An experiment adds
its own variant with :func:`register_planner` (any factory) or :func:`register_spec` (the
HRL controller over another :class:`~armreflex.sw.controller.PlannerSpec`, e.g. the floor
with the constant-velocity predictor), and changes a planner's settings with
:class:`PlannerOptions` (the APF gains, the global layer's where-needed step, the goal
handover, a backend hook, extra APF rows) instead of assigning into the library's modules.
The defaults of :class:`PlannerOptions` are the deployed planners, exactly.

The loop's decision period (:attr:`PlannerOptions.decision_period_s`) is a setting every
planner takes: the HRL controller is built for it (and a learned actor refuses a rate it
was not trained at); the rule-based planners (``astar-apf``, ``astar-attract``, ``ompl``,
the MPC) read the world's (``world.config.decision_period_s``, ``max_dq_rad``) at every
decision and run at any rate.

A variant registered at run time reaches the worker processes forked after it (those of
:func:`armreflex.app.evaluate.evaluate`), not Ray tasks, which start from a fresh import.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

from armreflex.sim.rates import REFERENCE_PERIOD_S
from armreflex.sw.apf import APFGains
from armreflex.sw.astar_apf import TUNED_GAINS, AStarAPFPlanner
from armreflex.sw.backends import BackendHook
from armreflex.sw.controller import (
    GOAL_HANDOVER_M,
    HANDOVER_HOLD_S,
    SPECS,
    HRLController,
    PlannerSpec,
    make_learned_planner,
)
from armreflex.sw.local_obs import APFRows
from armreflex.sw.mpc import MPC_PLANNERS, make_mpc_planner
from armreflex.sw.ompl_planner import OMPLPlanner

if TYPE_CHECKING:
    from armreflex.sw.episode import Planner


@dataclass(frozen=True)
class PlannerOptions:
    """A planner's settings beyond its name; the defaults are the deployed planner's.

    A planner refuses (``ValueError``) an option it has no use for, so a setting is never
    dropped in silence. Hooks (``wrap_backend``, ``apf_rows``) must be picklable
    (module-level classes or functions) to reach evaluation worker processes.

    Attributes
    ----------
    apf_gains : APFGains or None
        The APF step's gains (goal fade ``goal_fade_m``, influence radius ``d0_m``, …):
        the HRL controller's prior (the actor's ``dq_hint``, the floor's action, the goal
        handover), and the A*+APF and OMPL trackers. None: each planner's own (the
        deployed :class:`~armreflex.sw.apf.APFGains`; ``TUNED_GAINS`` for ``astar-apf``;
        no repulsion for ``astar-attract``).
    where_needed : bool
        The global layer's where-needed step
        (:class:`~armreflex.sw.global_plan.GlobalLayer`); False: the dense layer before it.
        HRL controller only.
    goal_handover_m : float or None
        Radius of the controller's goal handover, m; None: off
        (:class:`~armreflex.sw.controller.HRLController`). HRL controller only.
    handover_hold_s : float
        Time without progress that hands over, s. HRL controller only.
    wrap_backend : BackendHook or None
        Wraps the backend that answers the controller's decisions
        (:data:`armreflex.sw.backends.BackendHook`, e.g.
        :class:`~armreflex.sw.backends.WrapFloatActor`). HRL controller only.
    apf_rows : APFRows or None
        Extra rows of the controller's APF step (:data:`armreflex.sw.local_obs.APFRows`,
        e.g. repulsion from predicted approaches). HRL controller only.
    decision_period_s : float
        The loop's decision period, s (:mod:`armreflex.sim.rates`; 0.04 s = 25 Hz): a
        setting of the whole loop, which every planner takes (:data:`LOOP_OPTIONS`). The
        world it runs in must decide at the same period.
    interlock : {"image", "radii", "ssm"}
        The interlock the planner's image is run under
        (:func:`armreflex.hw_model.interlock.image_under`): ``"image"``, the image's own
        (the shipped images: the fixed radii), or the shipped radii or SSM settings. A
        setting of the loop (:data:`LOOP_OPTIONS`): a planner without an interlock
        (``astar-apf``, ``astar-attract``, ``ompl``, ``hrl-nointerlock``) runs without one.
    min_closing_speed_mps : float
        SSM's closing-speed floor, m/s (a scene's ``[interlock] min_closing_speed_mps``;
        0: none); raises an SSM interlock's own floor, never lowers it. A loop setting,
        as ``interlock``; the radii have no closing speed.
    """

    apf_gains: APFGains | None = None
    where_needed: bool = True
    goal_handover_m: float | None = GOAL_HANDOVER_M
    handover_hold_s: float = HANDOVER_HOLD_S
    wrap_backend: BackendHook | None = None
    apf_rows: APFRows | None = None
    decision_period_s: float = REFERENCE_PERIOD_S
    interlock: str = "image"
    min_closing_speed_mps: float = 0.0

    def changed(self) -> tuple[str, ...]:
        """The names of the options set away from their defaults."""
        default = PlannerOptions()
        return tuple(f.name for f in dataclasses.fields(self)
                     if getattr(self, f.name) != getattr(default, f.name))

    def check_only(self, planner: str, allowed: tuple[str, ...]) -> None:
        """Raise ``ValueError`` when an option outside ``allowed`` is set for ``planner``
        (the loop's settings, :data:`LOOP_OPTIONS`, are every planner's)."""
        extra = [name for name in self.changed()
                 if name not in allowed and name not in LOOP_OPTIONS]
        if extra:
            raise ValueError(f"planner {planner!r} takes no option {', '.join(extra)} "
                             f"(it takes {', '.join(allowed) or 'none'})")

    def controller_kwargs(self) -> dict[str, Any]:
        """These options as :class:`~armreflex.sw.controller.HRLController` arguments."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


LOOP_OPTIONS: tuple[str, ...] = ("decision_period_s", "interlock", "min_closing_speed_mps")
"""Options of the whole loop, which every planner takes (never refused by
:meth:`PlannerOptions.check_only`)."""

PlannerFactory: TypeAlias = Callable[[str, bool, PlannerOptions], "Planner"]
"""Builds a planner: ``factory(backend, realtime, options)``; ``backend`` is the local
actor's accelerator backend (``float``, ``fixed``, ``rtl``), ``realtime`` holds late
decisions (the demo)."""

_REGISTRY: dict[str, PlannerFactory] = {}
_BUILT_IN: set[str] = set()


def register_planner(name: str, factory: PlannerFactory, *, replace: bool = False) -> None:
    """Make ``name`` a planner of :func:`make_planner` (and so of evaluation).

    Parameters
    ----------
    name : str
        The planner's name; not a shipped planner's.
    factory : PlannerFactory
        ``factory(backend, realtime, options) -> Planner``.
    replace : bool
        Replace an earlier registration of ``name`` (never a shipped planner's).

    Raises
    ------
    ValueError
        An empty name, a shipped planner's name, or a name taken without ``replace``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"planner name {name!r}: must be a non-empty string")
    if name in _BUILT_IN:
        raise ValueError(f"planner {name!r} is a shipped planner; register a variant under "
                         "another name")
    if name in _REGISTRY and not replace:
        raise ValueError(f"planner {name!r} is already registered (replace=True replaces it)")
    _REGISTRY[name] = factory


def unregister_planner(name: str) -> None:
    """Remove a variant registered with :func:`register_planner` (absent names are ignored)."""
    if name in _BUILT_IN:
        raise ValueError(f"planner {name!r} is a shipped planner and stays registered")
    _REGISTRY.pop(name, None)


@dataclass(frozen=True)
class SpecPlanner:
    """A :data:`PlannerFactory` of the HRL controller over one :class:`PlannerSpec`.

    Attributes
    ----------
    name : str
        The planner's name.
    spec : PlannerSpec
        Its files and options (see :data:`armreflex.sw.controller.SPECS`).
    """

    name: str
    spec: PlannerSpec

    def __call__(self, backend: str, realtime: bool, options: PlannerOptions) -> HRLController:
        """The controller, from the models folder (:func:`~armreflex.common.files.models_dir`)."""
        return HRLController.from_spec(self.spec, self.name, backend, realtime=realtime,
                                       **options.controller_kwargs())


def register_spec(name: str, spec: PlannerSpec, *, replace: bool = False) -> None:
    """Register the HRL controller over ``spec`` as planner ``name`` (a learned variant).

    For example the floor with the constant-velocity predictor::

        register_spec("apf-cv", dataclasses.replace(SPECS["apf"], predictor="cv"))

    Parameters and errors are :func:`register_planner`'s.
    """
    register_planner(name, SpecPlanner(name, spec), replace=replace)


def planner_names() -> tuple[str, ...]:
    """Every planner :func:`make_planner` builds now: :data:`PLANNERS`, then the variants."""
    return tuple(_REGISTRY)


def make_planner(name: str, backend: str = "float", realtime: bool = False,
                 options: PlannerOptions | None = None) -> Planner:
    """Build a planner by name (one of :func:`planner_names`).

    Parameters
    ----------
    name : str
        ``astar-apf`` (the tuned A*+APF baseline), ``astar-attract`` (A* without
        repulsion), ``ompl`` (RRT-Connect), a planner of
        :data:`armreflex.sw.controller.SPECS` (``apf``, the prior-only floor, ``hrl``,
        ``hrl-nointerlock``, ``hrl-nolstm``, ``hrl-fixed``, ``sac-only``, ``ddpg``), the
        sampling MPC (``mpc``, ``mpc-cv``; ``mpc-oracle``, the privileged measuring
        instrument, :mod:`armreflex.sw.mpc`), or a registered variant.
    backend : {"float", "fixed", "rtl"}
        Accelerator backend of the local actor (learned planners only).
    realtime : bool
        Hold decisions that miss their wall-clock deadline (the demo). Off
        for evaluation: results then do not depend on the machine's load.
    options : PlannerOptions, optional
        Settings beyond the name (default: the deployed planner's).

    Raises
    ------
    ValueError
        An unknown name, an option the planner does not take, or missing models.
    """
    factory = _REGISTRY.get(name)
    if factory is None:
        raise ValueError(f"unknown planner {name!r}; choose one of {list(planner_names())}")
    return factory(backend, realtime, options if options is not None else PlannerOptions())


def _astar_apf(backend: str, realtime: bool, options: PlannerOptions) -> Planner:
    """The tuned A*+APF baseline."""
    options.check_only("astar-apf", ("apf_gains",))
    return AStarAPFPlanner(gains=options.apf_gains or TUNED_GAINS)


def _astar_attract(backend: str, realtime: bool, options: PlannerOptions) -> Planner:
    """The APF ablation of A*+APF: attraction only."""
    options.check_only("astar-attract", ("apf_gains",))
    return AStarAPFPlanner(gains=options.apf_gains or APFGains(rep_scale=0.0))


def _ompl(backend: str, realtime: bool, options: PlannerOptions) -> Planner:
    """RRT-Connect with the repulsive tracker."""
    options.check_only("ompl", ("apf_gains",))
    return OMPLPlanner(gains=options.apf_gains)


@dataclass(frozen=True)
class MPCFactory:
    """The factory of an MPC planner (:data:`armreflex.sw.mpc.MPC_PLANNERS`), picklable.

    Attributes
    ----------
    name : str
        ``mpc``, ``mpc-cv`` or ``mpc-oracle``.
    config : str, optional
        Its settings file (default: the shipped ``sw/configs/mpc.toml``); a variant's,
        for a settings sweep (``experiments/mpc_settings.py``).
    """

    name: str
    config: str | None = None

    def __call__(self, backend: str, realtime: bool, options: PlannerOptions) -> Planner:
        options.check_only(self.name, ())
        return make_mpc_planner(self.name, backend, realtime,
                                config=None if self.config is None else Path(self.config),
                                decision_period_s=options.decision_period_s,
                                interlock=options.interlock,
                                min_closing_speed_mps=options.min_closing_speed_mps)


@dataclass(frozen=True)
class _Shipped:
    """The factory of a shipped learned planner (a key of ``SPECS``)."""

    name: str

    def __call__(self, backend: str, realtime: bool, options: PlannerOptions) -> Planner:
        return make_learned_planner(self.name, backend, realtime, options)


def _register_shipped() -> tuple[str, ...]:
    """Register the shipped planners, in the CLI's order; returns their names."""
    # a new shipped planner is one more entry here, and in app/cli.py
    built_in: dict[str, PlannerFactory] = {
        "apf": _Shipped("apf"), "astar-apf": _astar_apf, "ompl": _ompl,
        "hrl": _Shipped("hrl"), "sac-only": _Shipped("sac-only"), "ddpg": _Shipped("ddpg"),
        "hrl-nointerlock": _Shipped("hrl-nointerlock"), "hrl-nolstm": _Shipped("hrl-nolstm"),
        "hrl-fixed": _Shipped("hrl-fixed"), "astar-attract": _astar_attract,
        "reflex": _Shipped("reflex"), "reflex-oracle": _Shipped("reflex-oracle"),
        "reflex-nolstm": _Shipped("reflex-nolstm"), "reflex-goal": _Shipped("reflex-goal"),
        **{name: MPCFactory(name) for name in MPC_PLANNERS},
    }
    missing = set(SPECS) - set(built_in)
    if missing:  # every shipped spec is a planner by its own name
        raise RuntimeError(f"planners.py: SPECS {sorted(missing)} are not registered")
    for name, factory in built_in.items():
        _REGISTRY[name] = factory
        _BUILT_IN.add(name)
    return tuple(built_in)


PLANNERS: tuple[str, ...] = _register_shipped()
"""The shipped planners :func:`make_planner` builds, by CLI name (variants registered at
run time are in :func:`planner_names`)."""
