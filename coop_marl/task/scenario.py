"""Scenarios as data: one TOML file in ``envs/`` validated into a frozen :class:`Scenario`.

Unknown keys, wrong types and out-of-range values are :class:`~coop_marl.errors.ScenarioError`
with the offending key path, what was expected and the valid keys.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import os
import sys
import types
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

from ..errors import ScenarioError, ScenarioWarning, nearest
from ..sim.paths import obstacle_motion
from ..sim.robots import ROBOTS, get_robot
from ..sim.world import DEFAULT_ARMS_PER_WORLD
from ..specs import (
    READ_BY,
    CameraSpec,
    ChannelSpec,
    DynamicsSpec,
    EventSpec,
    FormationSpec,
    GainSpec,
    InitSpec,
    LayoutSpec,
    ObserverSpec,
    ObstacleSpec,
    ReferenceSpec,
    RewardSpec,
    SuccessSpec,
    TopologySpec,
    check_gains,
    require,
)
from .events import EventSchedule
from .family import Family, list_families, load_family, versioned_seed
from .topology import build_graph, check_informed, largest_observer_mode
from .trajectory import Reference, base_transforms, formation_offsets

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["MAX_ARMS", "UNDIGESTED", "Scenario", "draw_scenario", "list_scenarios", "load_scenario", "scenario_dir", "split_names", "draw_held"]

#: the most arms a scenario may have (validation and the env hold N×N tables)
MAX_ARMS = 10_000

#: the fields :meth:`Scenario.digest` leaves out: they change no episode
UNDIGESTED = frozenset({"source", "description", "tags", "camera", "arms_per_world"})


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario. Build with :func:`load_scenario` or :meth:`from_dict`.

    ``neighbor_slots``: the neighbour slots of every arm's observation (``docs/environment.md``), empty ones
    masked. It fixes the observation's width whatever the graph, so that a policy trained on one
    scenario acts on any scenario of the same robot. Left out: 6 (the bundled scenarios' largest
    degree is 5), or the graph's largest degree where that is more (a dense graph then has wider
    observations than the bundled policies take). Set, it must be at least the largest degree.

    ``arms_per_world``: dynamic mode steps groups of arms that cannot touch each other in separate
    PyBullet clients of at most this many arms (0: every arm in one client;
    ``docs/performance.md``). The same model (Bullet's solver only visits the constraints in
    another order), so it is not part of :meth:`digest`.
    """

    name: str = "custom"
    version: int = 0
    description: str = ""
    tags: tuple[str, ...] = ()
    robot: str = "iiwa"
    num_arms: int = 4
    physics: Literal["kinematic", "dynamic"] = "kinematic"
    dt: float = 0.02
    max_cycles: int = 500
    informed: tuple[int, ...] = (0,)
    terminate_on_collision: bool = False
    neighbor_slots: int | None = None
    arms_per_world: int = DEFAULT_ARMS_PER_WORLD
    layout: LayoutSpec = field(default_factory=LayoutSpec)
    topology: TopologySpec = field(default_factory=TopologySpec)
    formation: FormationSpec = field(default_factory=FormationSpec)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    obstacles: tuple[ObstacleSpec, ...] = ()
    events: tuple[EventSpec, ...] = ()
    channel: ChannelSpec = field(default_factory=ChannelSpec)
    gains: GainSpec = field(default_factory=GainSpec)
    observer: ObserverSpec = field(default_factory=ObserverSpec)
    reward: RewardSpec = field(default_factory=RewardSpec)
    dynamics: DynamicsSpec = field(default_factory=DynamicsSpec)
    init: InitSpec = field(default_factory=InitSpec)
    success: SuccessSpec = field(default_factory=SuccessSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    source: str | None = None

    def digest(self) -> str:
        """A short hash of what makes the scenario's episodes: every field but those that change no
        episode (:data:`UNDIGESTED`: the file's path, the description, the tags and the camera).
        What a result or a checkpoint was made on, whatever the file was called or said of itself."""
        import hashlib
        import json

        data = {k: v for k, v in self.to_dict().items() if k not in UNDIGESTED}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def id(self) -> str:
        """Versioned name, e.g. ``ring4-v0``."""
        return f"{self.name}-v{self.version}"

    def __post_init__(self):
        _validate(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | None = None) -> Scenario:
        """Validate a mapping (as read from TOML) into a Scenario."""
        data = dict(data)
        if source is not None:
            data.setdefault("source", source)
        _refuse_idle_obstacle_keys(data.get("obstacles"))
        return _build(cls, data, "scenario")

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a mapping ``from_dict`` reads back. Keys added after a scenario's
        results were recorded are left out while they hold their defaults (the ideal
        ``channel``, an event's ``channel``), so that its :meth:`digest` stays what it was."""
        data = dataclasses.asdict(self)
        if self.channel == ChannelSpec():
            del data["channel"]
        elif self.channel.capacity is None:  # (added with the shared medium: the channels before keep their digests)
            del data["channel"]["capacity"]
        for key in ("error_form", "error_scale"):  # the linear error term's scenarios keep their digests
            if data["reward"][key] == getattr(RewardSpec(), key) and self.reward.error_form == "linear":
                del data["reward"][key]
        if self.reward.message_cost == 0.0:  # (added with the learned gate: the scenarios before keep their digests)
            del data["reward"]["message_cost"]
        if self.success == SuccessSpec():  # (added with the success records: the scenarios before keep their digests)
            del data["success"]
        for ev in data["events"]:
            if ev["channel"] is None:
                del ev["channel"]
            elif ev["channel"]["capacity"] is None:
                del ev["channel"]["capacity"]
        return data

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy with top-level fields replaced.

        Besides every top-level field, the fields of ``gains``, ``reward``, ``dynamics`` and
        ``init`` are accepted by name (``c0=2.0``). A string for a table field sets its kind
        (``topology="star"``, ``reference="static"``); a dict replaces the whole table.
        """
        if not overrides:
            return self
        data = self.to_dict()
        top = {f.name for f in dataclasses.fields(Scenario)}
        routed = {
            sub: {f.name for f in dataclasses.fields(t)}
            for sub, t in (("gains", GainSpec), ("reward", RewardSpec), ("dynamics", DynamicsSpec), ("init", InitSpec))
        }
        for key, value in overrides.items():
            if key in top:
                if key in _TABLES and isinstance(value, str):
                    value = {"kind": value}
                data[key] = value
                continue
            owner = [sub for sub, names in routed.items() if key in names]
            if len(owner) != 1:
                raise ScenarioError(unknown_override(key))
            data[owner[0]][key] = value
        _refuse_idle_obstacle_keys(overrides.get("obstacles"))  # the rest of data is complete by construction
        return _build(Scenario, data, "scenario")


_TABLES = {"layout", "topology", "formation", "reference"}


@functools.cache
def override_keys() -> tuple[str, ...]:
    """Every key :meth:`Scenario.with_overrides` accepts, sorted (the classes do not change)."""
    subs = (GainSpec, RewardSpec, DynamicsSpec, InitSpec)
    return tuple(sorted({f.name for t in (Scenario, *subs) for f in dataclasses.fields(t)}))


def unknown_override(key: Any, also: tuple[str, ...] = ()) -> str:
    """The error for an override ``key`` that is no scenario field: the nearest valid key (or of
    ``also``, a caller's own keyword arguments) when one is close, and the valid keys."""
    valid = list(override_keys())
    hint = nearest(key, also, "the argument ") or nearest(key, valid)
    return f"unknown override {key!r}{hint}; valid keys are {valid}"


#: the obstacle keys that mean something only for one kind of motion
_MOTION_KEYS = {"static": (), "circle": ("radius", "period"), "path": ("points", "speed")}


def _refuse_idle_obstacle_keys(obstacles: Any) -> None:
    """A key that does nothing where it stands is an error, not a silent default: ``radius`` on a
    static sphere is a motion radius, not the sphere's (that is ``size = [r]``)."""
    if not isinstance(obstacles, (list, tuple)):
        return
    for k, ob in enumerate(obstacles):
        if not isinstance(ob, dict):
            continue
        motion = ob.get("motion", "static")
        if not isinstance(motion, str) or motion not in _MOTION_KEYS:
            continue  # a wrong motion is the type check's to name
        idle = sorted(key for other, keys in _MOTION_KEYS.items() if other != motion for key in keys if key in ob)
        if idle:
            hint = " (the size of a sphere is size = [radius])" if "radius" in idle else ""
            raise ScenarioError(
                f"obstacles[{k}]: {idle} do nothing for motion = {motion!r}{hint}; they are for motion "
                + " or ".join(repr(m) for m, keys in _MOTION_KEYS.items() if set(idle) & set(keys))
            )




def _warn_idle_table_keys(s: Scenario) -> None:
    """A :class:`~coop_marl.errors.ScenarioWarning` for a table key set away from its default
    for a kind that does not read it (``edges`` on a ``ring`` topology, ``radius`` on a ``line``
    layout): not silent, and not an error, since a file edited from another kind keeps such
    keys harmlessly."""
    for (table, key), kinds in READ_BY.items():
        spec = getattr(s, table)
        value, default = getattr(spec, key), getattr(type(spec)(), key)
        if spec.kind not in kinds and value != default:
            text = (f"scenario {s.name!r}: {table}.{key} = {_plain(value)} does nothing for {table}.kind = {spec.kind!r} "
                    f"(it is read by kind {' or '.join(map(repr, kinds))}); remove it, or change the kind")
            if text not in _WARNED:  # once a process (a scenario is validated at every override)
                _WARNED.add(text)
                warnings.warn_explicit(ScenarioWarning(text), ScenarioWarning, s.source or f"<scenario {s.name}>", 0)


#: the idle-key warnings given in this process
_WARNED: set[str] = set()


def _plain(value: Any) -> Any:
    """``value`` as the scenario file writes it (tuples as lists)."""
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


@functools.cache
def _fields(tp: type) -> tuple[dict[str, Any], list[str]]:
    """A dataclass's resolved field types and its field names (resolving them is most of a
    scenario's validation time, and the classes do not change)."""
    return typing.get_type_hints(tp), [f.name for f in dataclasses.fields(tp)]


def _build(tp: Any, value: Any, where: str) -> Any:
    """Convert ``value`` to type ``tp`` recursively, raising ScenarioError with the key path."""
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ScenarioError(f"{where} must be a table; got {value!r}")
        hints, names = _fields(tp)
        unknown = sorted(set(value) - set(names))
        if unknown:
            said = ", ".join(f"{k!r}{nearest(k, names)}" for k in unknown)
            raise ScenarioError(f"unknown key{'s' if len(unknown) > 1 else ''} {said} in {where}; valid keys are {names}")
        kwargs = {k: _build(hints[k], v, f"{where}.{k}") for k, v in value.items()}
        return tp(**kwargs)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _build(arg, value, where)
            except ScenarioError as e:
                errors.append(str(e))
        raise ScenarioError(errors[0] if len(errors) == 1 else f"{where}: {value!r} fits none of {args}")
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ScenarioError(f"{where} = {value!r} is not valid; expected one of {list(allowed)}")
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{where} must be a list; got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{where} must have {len(args)} entries; got {list(value)!r}")
        return tuple(_build(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where} must be a number; got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where} must be finite; got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where} must be an integer; got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where} must be true or false; got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where} must be a string; got {value!r}")
        return value
    raise ScenarioError(f"{where}: unsupported type {_type_name(tp)}")  # pragma: no cover


def _validate(s: Scenario) -> None:
    require(s.robot in ROBOTS, f"robot = {s.robot!r} is unknown{nearest(s.robot, ROBOTS)}; expected one of {sorted(ROBOTS)}")
    require(s.num_arms >= 1, f"num_arms = {s.num_arms} must be at least 1")
    require(s.num_arms <= MAX_ARMS, f"num_arms = {s.num_arms} is more than {MAX_ARMS}, the most this package is measured "
             f"with (docs/environment.md, 'Many arms'); use at most {MAX_ARMS}, or split the system")
    cam = s.camera
    require(1 <= cam.width <= 8192 and 1 <= cam.height <= 8192,
             f"camera = {cam.width}×{cam.height} px; expected 1 to 8192 px a side")
    require(s.dt > 0, f"dt = {s.dt} must be > 0 [s]")
    require(s.max_cycles >= 1, f"max_cycles = {s.max_cycles} must be at least 1")
    require(s.arms_per_world >= 0, f"arms_per_world = {s.arms_per_world} must be >= 0 (0: every arm in one PyBullet client)")
    g = s.gains
    check_gains(g, s.dt)
    robot = get_robot(s.robot)
    span = float(min(u - l for l, u in zip(robot.lower, robot.upper)))
    require(
        2 * g.epsilon < span,
        f"gains.epsilon = {g.epsilon} rad leaves no room: the {s.robot}'s narrowest joint range is "
        f"{span:.3f} rad, which must exceed 2·epsilon",
    )
    d = s.dynamics
    require(d.substeps >= 1, f"dynamics.substeps = {d.substeps} must be >= 1")
    for key in ("actuator_lag", "joint_friction", "payload", "sensor_noise"):
        require(getattr(d, key) >= 0, f"dynamics.{key} = {getattr(d, key)} must be >= 0")
    require(s.reward.error_scale > 0, f"reward.error_scale = {s.reward.error_scale} must be > 0 [m] (the error at which "
             "the log error term reaches ln 2)")
    require(math.isfinite(s.reward.message_cost) and s.reward.message_cost >= 0,
             f"reward.message_cost = {s.reward.message_cost} must be a finite number >= 0 (the reward taken per message "
             "sent; 0 prices none)")
    ok = s.success
    require(ok.tolerance > 0, f"success.tolerance = {ok.tolerance} must be > 0 [m] (the largest error of an arm in formation; "
             "default 0.001)")
    require(ok.window > 0, f"success.window = {ok.window} must be > 0 [s] (the episode's last seconds that must be in "
             "formation; default 2)")
    require(s.init.q_noise >= 0, f"init.q_noise = {s.init.q_noise} must be >= 0 [rad]")
    try:
        check_informed(s.informed, s.num_arms)
    except ScenarioError as e:
        raise ScenarioError(f"informed: {e}") from None
    _warn_idle_table_keys(s)
    _validate_shapes(s)
    _validate_events(s)
    _validate_observer(s)
    _validate_geometry(s, robot)
    c = s.camera
    require(c.width > 0 and c.height > 0, f"camera size {c.width}×{c.height} must be positive")


def _validate_shapes(s: Scenario) -> None:
    """The layout's, the formation's, the reference's and the obstacles' tables each whole and positive."""
    lay = s.layout
    if lay.kind == "explicit":
        require(
            len(lay.poses) == s.num_arms,
            f"layout.poses lists {len(lay.poses)} poses for num_arms = {s.num_arms}; give one "
            "[x, y, z, yaw] per arm",
        )
        for i, pose in enumerate(lay.poses):
            require(len(pose) == 4, f"layout.poses[{i}] = {list(pose)} must be [x, y, z, yaw]")
    if lay.kind == "grid" and lay.rows is not None:
        require(
            lay.rows >= 1 and s.num_arms % lay.rows == 0,
            f"layout.rows = {lay.rows} does not divide num_arms = {s.num_arms}",
        )
    require(lay.radius > 0 and lay.spacing > 0, "layout.radius and layout.spacing must be > 0 [m]")
    f = s.formation
    if f.kind == "explicit":
        require(
            len(f.offsets) == s.num_arms,
            f"formation.offsets lists {len(f.offsets)} offsets for num_arms = {s.num_arms}",
        )
    r = s.reference
    require(r.period > 0, f"reference.period = {r.period} must be > 0 [s]")
    require(r.radius >= 0, f"reference.radius = {r.radius} must be >= 0 [m]")
    if r.kind == "waypoints":
        require(len(r.points) >= 1, "reference.points must list at least one [x, y, z] waypoint")
        require(r.speed > 0, f"reference.speed = {r.speed} must be > 0 [m/s]")
    for k, ob in enumerate(s.obstacles):
        want = 1 if ob.shape == "sphere" else 3
        require(
            len(ob.size) == want and all(v > 0 for v in ob.size),
            f"obstacles[{k}].size = {list(ob.size)}: a {ob.shape} needs {want} positive "
            f"{'radius' if want == 1 else 'half extents'} [m]",
        )
        if ob.motion == "path":
            require(len(ob.points) >= 2, f"obstacles[{k}]: motion 'path' needs at least two points")
            require(ob.speed > 0, f"obstacles[{k}].speed = {ob.speed} must be > 0 [m/s]")
        if ob.motion == "circle":
            require(ob.period > 0, f"obstacles[{k}].period = {ob.period} must be > 0 [s]")


def _validate_geometry(s: Scenario, robot) -> None:
    """Bases apart, obstacles off the bases, and the reference within some arm's reach."""
    import numpy as np

    bases = base_transforms(s, robot)
    pos = bases[:, :3, 3]
    if s.num_arms > 1:
        from scipy.spatial import cKDTree

        near, other = cKDTree(pos).query(pos, k=2)  # each base's nearest other base (no N×N table)
        i = int(np.argmin(near[:, 1]))
        j, gap = int(other[i, 1]), float(near[i, 1])
        require(
            gap >= 2 * robot.link_radius,
            f"arms {min(i, j)} and {max(i, j)} stand {gap:.3f} m apart, closer than two base radii "
            f"({2 * robot.link_radius:.2f} m); spread the layout (radius or spacing)",
        )
    base_half = np.array([robot.link_radius, robot.link_radius, 0.15])  # the base column, 0.3 m tall
    base_centre = pos + np.array([0.0, 0.0, 0.15])
    for k, ob in enumerate(s.obstacles):
        extent = np.full(3, ob.size[0]) if ob.shape == "sphere" else np.asarray(ob.size)
        times = np.linspace(0.0, ob.period, 9) if ob.motion == "circle" else [0.0]
        for t in times:
            centre, _ = obstacle_motion(ob, float(t))
            overlap = np.all(np.abs(base_centre - centre) < base_half + extent, axis=1)
            if overlap.any():
                a = int(np.flatnonzero(overlap)[0])
                raise ScenarioError(
                    f"obstacles[{k}] ({ob.shape} at {np.round(centre, 3).tolist()}) overlaps the base of arm {a} "
                    f"at {np.round(pos[a], 3).tolist()}; move it at least {robot.link_radius} m away"
                )
    offsets, centroid = formation_offsets(s, robot, bases)
    ref = Reference(s.reference, centroid)
    period = s.reference.period if s.reference.kind in ("circle", "figure8") else s.max_cycles * s.dt
    for t in np.linspace(0.0, period, 9):
        r_d, _ = ref(float(t))
        dist = np.linalg.norm(r_d + offsets - pos, axis=1)
        require(
            dist.min() <= robot.reach,
            f"the reference at t = {t:.1f} s ({np.round(r_d, 3).tolist()}) is out of every arm's reach: the "
            f"nearest target is {dist.min():.2f} m from its base, the {robot.name} reaches {robot.reach:.2f} m; "
            "move reference.center or the formation",
        )


def _validate_observer(s: Scenario) -> None:
    """The observation's neighbour slots cover the graph; the reference observer's discrete
    stability, g·λ_max < 2, in every communication state."""
    g = s.observer.gain
    require(g > 0, f"observer.gain = {g} must be > 0 (1 is stable on every graph)")
    t = s.topology
    topo = build_graph(t.kind, s.num_arms, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub)
    degree = topo.max_degree
    require(
        s.neighbor_slots is None or (isinstance(s.neighbor_slots, int) and s.neighbor_slots >= max(degree, 1)),
        f"neighbor_slots = {s.neighbor_slots!r}: the {t.kind} graph of {s.num_arms} arms has an arm with {degree} "
        f"neighbours, so every observation needs at least {max(degree, 1)} neighbour slots; set neighbor_slots >= "
        f"{max(degree, 1)} (a policy trained with other slots cannot act on this scenario)",
    )
    if g <= 1.0:  # every mode lies in (0, 2) on any graph (coop_marl.comm.observer): stable, nothing to compute
        return
    for when, neighbors, rho in EventSchedule(s, topo).communication_states(lists=True):
        top = largest_observer_mode(neighbors, rho)
        if g * top >= 2.0:
            raise ScenarioError(
                f"observer.gain = {g} is unstable {when}: g·λ_max = {g * top:.3g} must be < 2 "
                f"(λ_max = {top:.3g} of the graph's observer modes); lower observer.gain "
                "(any value in (0, 1] is stable on every graph)"
            )


#: the longest delay + jitter a channel may have [steps] (a link keeps that many steps of messages)
MAX_LATENCY = 1000


def _validate_channel(c: ChannelSpec, where: str) -> None:
    require(0 <= c.delay <= MAX_LATENCY, f"{where}.delay = {c.delay} must be in 0..{MAX_LATENCY} [steps]")
    require(0 <= c.jitter <= MAX_LATENCY - c.delay,
             f"{where}.jitter = {c.jitter} must be in 0..{MAX_LATENCY - c.delay} [steps] (delay + jitter <= {MAX_LATENCY})")
    require(0.0 <= c.loss < 1.0, f"{where}.loss = {c.loss} must be a probability in [0, 1) (1 would cut every link)")
    require(c.period >= 1, f"{where}.period = {c.period} must be >= 1 [steps] (1: a message every step)")
    require(c.quantum >= 0.0, f"{where}.quantum = {c.quantum} must be >= 0 (0: values sent exact)")
    require(c.capacity is None or c.capacity >= 1,
             f"{where}.capacity = {c.capacity} must be a whole number of messages >= 1 (the most a receiver hears per step); "
             "leave the key out for no limit")


def _validate_events(s: Scenario) -> None:
    _validate_channel(s.channel, "channel")
    for k, ev in enumerate(s.events):
        where = f"events[{k}] ({ev.kind})"
        require((ev.step is None) != (ev.time is None), f"{where}: give exactly one of step or time")
        require(ev.step is None or ev.step >= 1, f"{where}: step = {ev.step} must be >= 1")
        require(ev.time is None or ev.time > 0, f"{where}: time = {ev.time} must be > 0 [s]")
        if ev.kind in ("leave", "join"):
            require(
                ev.arm is not None and 0 <= ev.arm < s.num_arms,
                f"{where}: arm = {ev.arm} must be an arm index in 0..{s.num_arms - 1}",
            )
        if ev.kind in ("link_down", "link_up"):
            require(ev.edge is not None, f"{where}: give the link as edge = [i, j]")
        require(ev.sigma >= 0, f"{where}: sigma = {ev.sigma} must be >= 0 [m]")
        require(0 <= ev.delay <= MAX_LATENCY, f"{where}: delay = {ev.delay} must be in 0..{MAX_LATENCY} [steps]")
        require((ev.kind == "channel") == (ev.channel is not None),
                 f"{where}: a channel event needs a channel table (channel = {{loss = 0.3}}), and only a channel event has one")
        if ev.channel is not None:
            _validate_channel(ev.channel, f"{where}.channel")
    if s.events:
        EventSchedule(s).check()
        _warn_late_events(s)


def _warn_late_events(s: Scenario) -> None:
    """A :class:`~coop_marl.errors.ScenarioWarning` naming the events after the episode's last step
    (``max_cycles``): they never fire. Not an error, since a cap on the episode (``--max-cycles``,
    the quick board) cuts a scenario's later events on purpose; once a process per scenario and cap."""
    late = [(k, ev, ev.at_step(s.dt)) for k, ev in enumerate(s.events) if ev.at_step(s.dt) > s.max_cycles]
    if not late:
        return
    said = ", ".join(f"events[{k}] ({ev.kind}) at step {step}" for k, ev, step in late)
    text = (f"scenario {s.name!r}: {len(late)} of its {len(s.events)} events come after the episode's last step "
            f"(max_cycles = {s.max_cycles}) and never fire: {said}; move them earlier or raise max_cycles")
    if text not in _WARNED:
        _WARNED.add(text)
        warnings.warn_explicit(ScenarioWarning(text), ScenarioWarning, s.source or f"<scenario {s.name}>", 0)


def scenario_dir() -> Path:
    """The folder of bundled scenario files (inside the wheel, or the source tree's ``envs/``)."""
    here = Path(__file__).resolve().parents[1]  # the package folder
    for candidate in (here / "envs", here.parent / "envs"):
        if candidate.is_dir():
            return candidate
    raise ScenarioError(f"no bundled scenario folder found next to {here}")  # pragma: no cover


def list_scenarios(tag: str | None = None) -> list[str]:
    """Names of the bundled scenarios, optionally only those carrying ``tag``."""
    names = sorted(p.stem for p in scenario_dir().glob("*.toml"))
    if tag is None:
        return names
    return [n for n in names if tag in load_scenario(n).tags]


def _read(path: Path) -> Scenario:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {e}") from None
    try:
        return Scenario.from_dict(data, source=str(path))
    except ScenarioError as e:  # the file named with what is wrong in it
        raise type(e)(f"scenario file {str(path)!r}: {e}") from None


@functools.lru_cache(maxsize=128)
def _bundled(path: str, mtime_ns: int, size: int) -> Scenario:
    """A bundled scenario file, validated (Scenarios are frozen: one object serves every caller)."""
    return _read(Path(path))


#: the ways to name a scenario, read by :func:`parse_name` at every door (``parallel_env``,
#: ``vector_env``, the command line, BenchMARL's task, TorchRL's env)
NAME_FORMS = (
    "NAME or NAME-vN (a bundled scenario)",
    "PATH.toml (a scenario file)",
    "FAMILY:SEED or FAMILY:SEED-vN (one draw of a family; SEED a whole number >= 0)",
    "FAMILY:test (the family's published test split)",
    "FAMILY:train (its train split)",
    "FAMILY:train@ROBOT (the train split for one robot: a new draw every reset)",
)


@dataclass(frozen=True)
class ScenarioName:
    """A scenario's name, read (:func:`parse_name`). ``kind``: ``"bundled"`` (``stem``, ``version``),
    ``"file"``, ``"draw"`` (``family``, ``seed``, ``version``), ``"test"``, ``"train"`` (``robot``
    when one is named: ``channel:train@iiwa``)."""

    text: str
    kind: str
    stem: str = ""
    family: str = ""
    seed: int | None = None
    version: int | None = None
    robot: str = ""

    @property
    def split(self) -> str:
        """The split a draw's seed falls in (``"test"``, ``"train"``, ``"none"``), or the split named."""
        if self.kind == "draw":
            return load_family(self.family).split_of(self.seed)
        return self.kind if self.kind in ("test", "train") else ""


def _ranges(seeds) -> str:
    """``0–23``, ``0–3, 7``: whole numbers as runs."""
    seeds, runs = sorted(seeds), []
    for s in seeds:
        if runs and s == runs[-1][1] + 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return ", ".join(f"{a}" if a == b else f"{a}–{b}" for a, b in runs)


def splits_said(fam: Family) -> str:
    """The family's splits in words: ``the test split is seeds 0–23, the train split every seed from 1000 on``."""
    return f"the test split is seeds {_ranges(fam.test)}, the train split every seed from {fam.train_from} on"


def _forms() -> str:
    return "; ".join(NAME_FORMS)


def parse_name(text: str | os.PathLike) -> ScenarioName:
    """Read a scenario's name (:data:`NAME_FORMS`) and check it: the family exists, the seed is a
    whole number >= 0, the version is the family's, the robot is one the family draws. A name
    that fits no form is a :class:`~coop_marl.errors.ScenarioError` naming it, the forms and the
    nearest right name. A draw is not drawn here (:func:`load_scenario` does that)."""
    import re

    text = str(text)
    path = Path(text)
    if path.is_file() or text.endswith(".toml"):
        return ScenarioName(text, "file")
    head, colon, tail = text.rpartition(":")
    if not colon:
        stem, version = text, None
        if "-v" in text:
            st, _, v = text.rpartition("-v")
            if v.isdigit():
                stem, version = st, int(v)
        if not (scenario_dir() / f"{stem}.toml").is_file():
            families = list_families()
            if stem in families:
                raise ScenarioError(f"scenario {text!r}: {stem!r} is a family of scenarios, not one; name one draw "
                                    f"({stem}:17), its test split ({stem}:test, on the board) or its train split "
                                    f"({stem}:train@ROBOT, for training)")
            near = nearest(stem, list_scenarios())
            if not near and nearest(stem, families):  # a family misspelt: its draws and splits are named with ':'
                fam = difflib.get_close_matches(stem, families, n=1)[0]
                near = f" (did you mean the family {fam!r}? one draw is {fam}:17, its test split {fam}:test)"
            raise ScenarioError(f"unknown scenario {text!r}{near}; bundled scenarios are {list_scenarios()}, "
                                f"families {families}; or pass a path to a .toml file")
        return ScenarioName(text, "bundled", stem=stem, version=version)
    if not head:
        raise ScenarioError(f"scenario {text!r}: nothing before the ':'; expected one of: {_forms()}")
    fam = _family_of(text, head, tail)
    if tail in ("test", "train"):
        return ScenarioName(text, tail, family=head)
    if tail.startswith("train@"):
        robot, robots = tail.partition("@")[2], robots_of(head)
        if robot not in robots:
            raise ScenarioError(f"scenario {text!r}: family {fam.name!r} draws {robots}, not {robot!r}"
                                f"{nearest(robot, robots)}; name one: {head}:train@{robots[0]}")
        return ScenarioName(text, "train", family=head, robot=robot)
    if tail.isdigit():
        return ScenarioName(text, "draw", family=head, seed=int(tail))
    seed = versioned_seed(tail)
    if seed is not None:
        version = int(tail.rpartition("-v")[2])
        if version != fam.version:
            raise ScenarioError(f"scenario {text!r}: family {fam.name!r} is version {fam.version}; ask for {head}:{seed}-v{fam.version}")
        return ScenarioName(text, "draw", family=head, seed=seed, version=version)
    raise ScenarioError(f"scenario {text!r}: {_bad_tail(head, fam, tail, re)}")


def _family_of(text: str, head: str, tail: str) -> Family:
    """The family ``head`` of the name ``text``; an unknown one names the nearest and the name it gives."""
    try:
        return load_family(head)
    except ScenarioError:
        names = list_families()
        near = difflib.get_close_matches(head, names, n=1)
        if head.endswith(".toml") or Path(head).is_file() or not near:
            raise
        raise ScenarioError(f"unknown scenario family {head!r}{nearest(head, names)}: {text!r} may be {near[0] + ':' + tail!r}; "
                            f"bundled families are {names}, or pass a path to a family .toml file") from None


def _bad_tail(head: str, fam: Family, tail: str, re) -> str:
    """What is wrong with ``FAMILY:tail`` and the right name."""
    seeds = splits_said(fam)
    if re.fullmatch(r"-\d+", tail):
        return f"seed {tail} is negative; a seed is a whole number >= 0 ({seeds}): {head}:{fam.test[0]}"
    m = re.fullmatch(r"(test|train)\[(.*)\]", tail)
    if m:
        split, index = m.groups()
        if split == "test" and index.isdigit():
            i = int(index)
            fix = (f"the test split's draw {i} is {head}:{fam.test[i]}" if i < len(fam.test)
                   else f"the test split has {len(fam.test)} draws")
        else:
            fix = f"name a draw by its seed: {head}:SEED"
        return f"a split takes no index ([{index}]); {fix} ({seeds}); the whole split is {head}:{split}"
    m = re.fullmatch(r"(\d+)(-v\d+)?@(.*)", tail)
    if m:
        seed, robot = int(m.group(1)), m.group(3)
        drawn = draw_scenario(f"{head}:{seed}").robot
        same = [f"{head}:{s}" for s in fam.test if draw_scenario(f"{head}:{s}").robot == robot]
        fix = f"the test draws with the {robot}: {', '.join(same)}; " if same else ""
        return (f"a draw's robot is drawn, not chosen: {head}:{seed} draws the {drawn}; {fix}"
                f"@ROBOT holds the robot of the train split only ({head}:train@{robot}, for training)")
    if tail.startswith("test@"):
        return f"the test split is published whole, robots and all: {head}:test; @ROBOT holds the robot of the train split only ({head}:train{tail[4:]})"
    return f"{tail!r} is no draw or split of family {fam.name!r}; expected one of: {_forms()}"


def _split_is_no_scenario(spec: ScenarioName) -> str:
    """Why a split is not one scenario, and where it is taken."""
    where = ("where a list of scenarios is taken (coop-marl leaderboard --scenarios {n})" if spec.kind == "test"
             else "to train on (coop_marl.vector_env('{n}@ROBOT'), coop-marl train --scenarios {n}, BenchMARL's "
                  "task('{n}@ROBOT')) or to the board (--scenarios {n}: its first 24 draws)")
    if spec.robot:
        return (f"scenario {spec.text!r} is the train split of family {spec.family!r}, a new draw every reset, not one "
                f"scenario: an env of it is coop_marl.vector_env({spec.text!r}), BenchMARL's task({spec.text!r}) "
                f"(coop_marl.learning.benchmarl_task) or coop-marl train --scenarios {spec.text}; one of its draws is "
                f"{spec.family}:{load_family(spec.family).train_from}")
    n = f"{spec.family}:{spec.kind}"
    return (f"scenario {spec.text!r} is the {spec.kind} split of family {spec.family!r}, not one scenario; name one draw as "
            f"{spec.family}:SEED, or pass the split " + where.format(n=n))


def draw_scenario(name: str) -> Scenario:
    """The scenario ``family:seed`` names (``channel:17``, ``channel:17-v0``, ``path/to/family.toml:3``):
    drawn from the family file by :mod:`coop_marl.task.family`, validated, cached per process.
    ``family:test`` and ``family:train`` are splits (lists of scenarios), not one: :func:`split_names`."""
    spec = parse_name(name)
    if spec.kind != "draw":
        raise ScenarioError(_split_is_no_scenario(spec) if spec.kind in ("test", "train") else
                            f"scenario {name!r} is no family draw; expected FAMILY:SEED (channel:17)")
    fam, seed = load_family(spec.family), spec.seed
    if fam.split_of(seed) == "none" and (fam.source, seed) not in _UNSPLIT:  # once a process per draw
        _UNSPLIT.add((fam.source, seed))
        warnings.warn(ScenarioWarning(f"scenario {name!r} is in neither split of family {fam.name!r} ({splits_said(fam)}): "
                                      f"it is a valid draw, but no published score is on it and no training run "
                                      f"draws it; for a held-out draw name a test seed ({spec.family}:{fam.test[0]})"), stacklevel=3)
    return _drawn(fam, seed)


#: the draws in neither split already told of in this process
_UNSPLIT: set[tuple[str, int]] = set()


@functools.lru_cache(maxsize=512)
def _drawn(fam: Family, seed: int) -> Scenario:
    return fam.draw(seed, load_scenario(fam.base), lambda data, source: Scenario.from_dict(data, source=source))


def draw_held(family: str, seed: int, **fixed: Any) -> Scenario:
    """The draw ``family:seed`` with dotted keys held to the values ``fixed`` (``robot="iiwa"``,
    ``num_arms=6``): the family conditioned on them (:meth:`~coop_marl.task.family.Family.draw`)."""
    fam = load_family(family)
    return _held(fam, seed, tuple(sorted(fixed.items())))


@functools.lru_cache(maxsize=1024)
def _held(fam: Family, seed: int, fixed: tuple) -> Scenario:
    return fam.draw(seed, load_scenario(fam.base), lambda data, source: Scenario.from_dict(data, source=source), dict(fixed))


def split_names(name: str, train_sample: int = 24) -> list[str]:
    """``family:test`` → the names of its published test draws; ``family:train`` → the first
    ``train_sample`` draws of its train split (a sample to score the generalisation gap on; a
    trainer draws from the whole split instead)."""
    head, _, tail = name.rpartition(":")
    fam = load_family(head)
    seeds = fam.test if tail == "test" else fam.train(train_sample)
    return [f"{head}:{s}" for s in seeds]


def load_scenario(name_or_path: str | Path = "ring4", **overrides: Any) -> Scenario:
    """Load a bundled scenario by name (``"ring4"`` or ``"ring4-v0"``), a TOML file by path, or a
    family's draw (``"channel:17"``); a name is read by :func:`parse_name`."""
    if isinstance(name_or_path, Scenario):
        return name_or_path.with_overrides(**overrides)
    if not isinstance(name_or_path, (str, os.PathLike)):
        hint = "; to make another env of an env's scenario, pass env.scenario" if isinstance(getattr(name_or_path, "scenario", None), Scenario) else ""
        raise ScenarioError(f"scenario = {name_or_path!r} (a {type(name_or_path).__name__}); expected a bundled scenario's name, "
                            f"a path to a .toml file or a Scenario{hint}")
    text = str(name_or_path)
    spec = parse_name(text)
    if spec.kind in ("test", "train"):
        raise ScenarioError(_split_is_no_scenario(spec))
    if spec.kind == "draw":
        return draw_scenario(text).with_overrides(**overrides)
    path, version = Path(text), spec.version
    if spec.kind == "bundled":
        path = scenario_dir() / f"{spec.stem}.toml"
    if not path.is_file():
        raise ScenarioError(f"scenario file {str(path)!r} does not exist")
    if path.parent == scenario_dir():  # a bundled file: read once per process (and again if it changes)
        stat = path.stat()
        scenario = _bundled(str(path), stat.st_mtime_ns, stat.st_size)
    else:
        scenario = _read(path)
    if version is not None and version != scenario.version:
        raise ScenarioError(
            f"scenario {text!r}: the bundled file is {scenario.id!r}; ask for that version"
        )
    return scenario.with_overrides(**overrides)


def robots_of(family: str) -> list[str]:
    """The robots a family's draws can have: its ``robot`` law's choices, a literal, or the base's."""
    fam = load_family(family)
    law = fam.laws.get("robot")
    if isinstance(law, dict) and "choice" in law:
        weights = law.get("weights", [1] * len(law["choice"]))
        return sorted({r for r, w in zip(law["choice"], weights) if w > 0})
    if isinstance(law, str):
        return [law]
    return [load_scenario(fam.base).robot]
