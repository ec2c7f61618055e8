"""Scenario families: a distribution over scenarios, drawn by seed (``docs/scenarios.md``, "Families").

A family is one TOML file in ``envs/families/``: a base scenario, the laws of the keys that
vary, generators of obstacles and events, and its splits. ``family:seed`` names one drawn,
validated scenario, the same on every machine::

    load_scenario("channel:17")          # a Scenario named "channel:17"
    load_family("channel").test          # the published test seeds
    coop-marl scenario show channel:17

**Determinism.** A draw reads only the raw 64-bit outputs of numpy's PCG64 seeded with
``SeedSequence([salt, seed, attempt])`` (``salt``: the family's name hashed with SHA-256), and
turns them into numbers itself: numpy guarantees the bit generator's stream, not its
distributions' algorithms, so this is what stays equal across machines and numpy versions.

**Invalid draws.** A drawn scenario is validated as any scenario file is. A draw that fails
(the reference out of reach, bases too close, an obstacle on a base, a graph wider than the
observation's slots, ...) is drawn again with ``attempt`` + 1, up to :data:`ATTEMPTS` times;
the scenario's description says which attempt it is. A seed none of whose attempts is valid is
a :class:`~coop_marl.errors.ScenarioError` naming the family, the seed and the last reason.

**Splits.** ``test``: the published seeds, never trained on. ``train``: every seed from
``train_from`` on (unbounded, disjoint from the test seeds by construction).
"""

from __future__ import annotations

import functools
import hashlib
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError, nearest
from ..specs import READ_BY

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["ATTEMPTS", "EVENT_KEYS", "LAWS", "OBSTACLE_KEYS", "TOP_KEYS", "Family", "family_dir", "is_family_name", "list_families", "load_family"]

#: the attempts a seed has to give a valid scenario
ATTEMPTS = 32
#: the laws a key's value may follow: name → what it draws
LAWS = {
    "uniform": "[lo, hi]: a real number uniformly in [lo, hi]",
    "log_uniform": "[lo, hi] (both > 0): a real number whose logarithm is uniform",
    "int": "[lo, hi]: a whole number in lo..hi, each equally likely",
    "choice": "[a, b, ...]: one of the values, equally likely (or by 'weights')",
    "subset": "[k_lo, k_hi]: k arms drawn from 0..N-1 (k in k_lo..min(k_hi, N)), sorted (for informed sets)",
    "arm": "'any' or 'uninformed': one arm index of the drawn scenario",
}
#: the options a law may carry beside its kind
_OPTIONS = {"weights": "choice", "per_arm": ("uniform", "log_uniform", "int")}
TOP_KEYS = ("name", "version", "description", "tags", "base", "splits", "laws", "obstacles", "events")
OBSTACLE_KEYS = ("count", "shape", "size", "motion", "radius", "period", "anchor", "offset")
EVENT_KEYS = ("kind", "probability", "step", "time", "arm", "edge", "informed", "sigma", "delay", "channel", "duration")


def family_dir() -> Path:
    """The folder of bundled family files (``envs/families/`` beside the bundled scenarios)."""
    here = Path(__file__).resolve().parents[1]  # the package folder
    for candidate in (here / "envs" / "families", here.parent / "envs" / "families"):
        if candidate.is_dir():
            return candidate
    return here.parent / "envs" / "families"  # pragma: no cover


def list_families() -> list[str]:
    """Names of the bundled families."""
    folder = family_dir()
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def is_family_name(text: str) -> bool:
    """Whether ``text`` reads as ``family:seed``, ``family:test`` or ``family:train`` (a family file's
    path may stand for the family: ``path/to/mine.toml:3``)."""
    head, colon, tail = text.rpartition(":")
    return bool(colon and head and tail and (tail.isdigit() or tail in ("test", "train") or versioned_seed(tail) is not None))


def versioned_seed(tail: str) -> int | None:
    """The seed of ``17-v0`` (a draw named with the family's version), else None."""
    seed, sep, version = tail.partition("-v")
    return int(seed) if sep and seed.isdigit() and version.isdigit() else None


@dataclass(frozen=True, eq=False)  # one object per file (load_family caches it): hashed by identity
class Family:
    """A validated family file. Draw its scenarios with :meth:`draw`."""

    name: str
    version: int
    description: str
    tags: tuple[str, ...]
    base: str
    test: tuple[int, ...]
    train_from: int
    laws: Mapping[str, Any]
    obstacles: Mapping[str, Any] | None
    events: tuple[Mapping[str, Any], ...]
    source: str

    @property
    def salt(self) -> int:
        return int.from_bytes(hashlib.sha256(self.name.encode()).digest()[:8], "little")

    def train(self, count: int, start: int = 0) -> list[int]:
        """``count`` seeds of the train split, from its ``start``-th on."""
        return list(range(self.train_from + start, self.train_from + start + count))

    def split_of(self, seed: int) -> str:
        """``"test"``, ``"train"``, or ``"none"`` for a seed below ``train_from`` outside the test split."""
        return "test" if seed in self.test else "train" if seed >= self.train_from else "none"

    def draw(self, seed: int, base, build: Callable[[dict, str], Any], fixed: Mapping[str, Any] | None = None):
        """The scenario of ``seed``: the first of its attempts that validates (module docstring).
        ``base``: the base scenario, loaded; ``build(data, source)``: the scenario validation
        (:meth:`coop_marl.task.scenario.Scenario.from_dict`; use
        :func:`coop_marl.task.scenario.load_scenario` with ``"family:seed"``, which passes both).
        ``fixed``: dotted keys held to a value (``{"robot": "iiwa", "num_arms": 6}``): every law
        is still drawn, in the same order, and these values replace the drawn ones: the family
        conditioned on them (a training copy's draws, :mod:`coop_marl.learning.randomise`)."""
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f"family {self.name!r}: seed {seed!r} must be a whole number >= 0")
        reason = ""
        for attempt in range(ATTEMPTS):
            try:
                return _attempt(self, seed, attempt, _Stream(self.salt, seed, attempt), base, build, fixed or {})
            except ScenarioError as e:
                reason = str(e)
        raise ScenarioError(f"family {self.name!r} ({self.source}): seed {seed} gave no valid scenario in {ATTEMPTS} attempts; "
                            f"the last: {reason}. Widen or move the laws that make invalid draws")


class _Stream:
    """Uniform numbers from PCG64's raw outputs only (the part of numpy's generators whose stream
    is guaranteed across versions and machines)."""

    def __init__(self, salt: int, seed: int, attempt: int):
        self._bits = np.random.PCG64(np.random.SeedSequence([salt, seed, attempt]))

    def unit(self) -> float:
        """A float in [0, 1) with 53 random bits."""
        return (int(self._bits.random_raw()) >> 11) * 2.0**-53

    def below(self, n: int) -> int:
        return min(int(self.unit() * n), n - 1)


def _attempt(fam: Family, seed: int, attempt: int, stream: _Stream, base, build, fixed: Mapping[str, Any]):
    data = base.to_dict()
    data.pop("source", None)
    drawn = {key: _draw_law(law, stream) for key, law in fam.laws.items()}  # every law, always: one stream order
    drawn.update(fixed)
    n = int(drawn.get("num_arms", data["num_arms"]))
    for key, value in drawn.items():
        if isinstance(value, _Deferred):
            value = value.resolve(n, data)  # an arm = 'uninformed' law reads the informed set drawn before it
        elif isinstance(value, _PerArm):
            value = value.times(n)
        _set(data, key, value, fam)
    _drop_idle(data, base)
    held = "".join(f",{k}={v}" for k, v in sorted(fixed.items()))
    split = fam.split_of(seed)
    data.update(name=f"{fam.name}:{seed}" + (f"[{held[1:]}]" if held else ""), version=fam.version, tags=list(dict.fromkeys([*fam.tags, "family", fam.name, split])),
                obstacles=list(data.get("obstacles", [])), events=list(data.get("events", [])))
    where = f"{split} split" if split != "none" else "in neither split"
    data["description"] = f"{drawn_description(data)} (draw {seed} of family {fam.name}, {where}, attempt {attempt})"
    first = build(data, fam.source)  # the graph, layout and reference, validated
    if fam.obstacles is None and not fam.events:
        return first
    if fam.obstacles is not None:
        data["obstacles"] = data["obstacles"] + _obstacles(fam.obstacles, first, stream)
    data["events"] = data["events"] + _events(fam.events, first, stream)
    data["description"] = f"{drawn_description(data)} (draw {seed} of family {fam.name}, {where}, attempt {attempt})"
    return build(data, fam.source)


def drawn_description(data: Mapping[str, Any]) -> str:
    """A drawn scenario (its dict) in words, as drawn: arms, graph, reference, channel, obstacles,
    events and physics (``6 iiwa on a ring graph, 1 informed; a circle reference (period 21 s);
    channel: delay 2 steps, 30% lost; no events``)."""
    n, informed = data["num_arms"], data.get("informed", [0])
    parts = [f"{n} {data['robot']} on a {data['topology']['kind']} graph, {len(informed)} informed"]
    ref = data["reference"]
    parts.append(f"a {ref['kind']} reference" + (f" (period {float(ref['period']):.0f} s)" if ref["kind"] != "static" else ""))
    parts.append(_channel_said(data.get("channel") or {}))
    obstacles = data.get("obstacles") or []
    if obstacles:
        moving = sum(1 for o in obstacles if o.get("motion", "static") != "static")
        parts.append(f"{len(obstacles)} obstacle{'s' if len(obstacles) > 1 else ''}" + (f" ({moving} moving)" if moving else ""))
    events = data.get("events") or []
    parts.append("events: " + ", ".join(_event_said(ev) for ev in events) if events else "no events")
    if data.get("physics", "kinematic") != "kinematic":
        parts.append(f"{data['physics']} physics")
    return "; ".join(parts)


def _channel_said(ch: Mapping[str, Any]) -> str:
    said = []
    for key in ("delay", "jitter"):
        if ch.get(key, 0):
            said.append(f"{key} {ch[key]} step{'s' if ch[key] != 1 else ''}")
    if ch.get("loss", 0):
        said.append(f"{100 * float(ch['loss']):.0f}% lost")
    if ch.get("period", 1) > 1:
        said.append(f"one message every {ch['period']} steps")
    if ch.get("quantum", 0):
        said.append(f"quantum {ch['quantum']:g}")
    if ch.get("capacity") is not None:
        said.append(f"a medium of capacity {ch['capacity']}")
    return "channel: " + ", ".join(said) if said else "an ideal channel"


def _event_said(ev: Mapping[str, Any]) -> str:
    when = f"at {float(ev['time']):.1f} s" if ev.get("time") is not None else f"at step {ev.get('step')}"
    what = {"channel": "a channel change", "link_down": "a link down", "link_up": "the link back", "noise": "message noise",
            "informed": "an informed-set change", "delay": "a message delay"}.get(ev["kind"], ev["kind"])
    if ev["kind"] in ("leave", "join"):
        what = f"arm {ev.get('arm')} {'leaves' if ev['kind'] == 'leave' else 'joins'}"
    return f"{what} {when}"


class _PerArm(float):
    """A drawn value to multiply by the drawn arm count (``per_arm = true``)."""

    def times(self, n: int):
        return float(self) * n


@dataclass(frozen=True)
class _Deferred:
    """A law that needs the drawn scenario (``subset``, ``arm``): its unit draws are taken when the
    law is drawn, so that the stream's order does not depend on the other values."""

    kind: str
    spec: Any
    units: tuple[float, ...]

    def resolve(self, n: int, data: dict):
        if self.kind == "subset":
            lo, hi = self.spec
            k = lo + min(int(self.units[0] * (min(hi, n) - lo + 1)), min(hi, n) - lo)
            order = np.argsort(np.array(self.units[1:1 + n]) if n <= len(self.units) - 1 else _more(self.units, n))
            return sorted(int(i) for i in order[:max(k, 1)])
        candidates = list(range(n))
        if self.spec == "uninformed":
            informed = set(data.get("informed", [0]))
            candidates = [i for i in candidates if i not in informed] or candidates
        return candidates[min(int(self.units[0] * len(candidates)), len(candidates) - 1)]


#: the most arms a subset law draws its order for at once (more arms extend it deterministically)
_SUBSET_UNITS = 64


def _more(units: tuple[float, ...], n: int) -> np.ndarray:
    """A deterministic order key for n > the units drawn: the drawn ones, then the arm index."""
    return np.concatenate([np.array(units[1:]), 1.0 + np.arange(n - len(units) + 1)])


def _draw_law(law: Any, stream: _Stream) -> Any:
    """A value from a key's law (a literal is itself)."""
    if not isinstance(law, Mapping) or not any(k in LAWS for k in law):
        return law
    kind = next(k for k in law if k in LAWS)
    spec = law[kind]
    u = stream.unit()
    if kind == "uniform":
        value = spec[0] + u * (spec[1] - spec[0])
    elif kind == "log_uniform":
        value = math.exp(math.log(spec[0]) + u * (math.log(spec[1]) - math.log(spec[0])))
    elif kind == "int":
        value = spec[0] + min(int(u * (spec[1] - spec[0] + 1)), spec[1] - spec[0])
    elif kind == "choice":
        weights = np.asarray(law.get("weights", [1.0] * len(spec)), dtype=float)
        k = int(np.searchsorted(np.cumsum(weights) / weights.sum(), u, side="right"))
        return spec[min(k, len(spec) - 1)]
    elif kind == "subset":
        return _Deferred(kind, tuple(spec), (u, *(stream.unit() for _ in range(_SUBSET_UNITS))))
    else:  # arm
        return _Deferred(kind, spec, (u,))
    return _PerArm(value) if law.get("per_arm") else value


def _set(data: dict, key: str, value: Any, fam: Family) -> None:
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ScenarioError(f"family {fam.name!r}: laws key {key!r}: {part!r} is not a table of the scenario")
        node = child
    node[parts[-1]] = value


def _drop_idle(data: dict, base) -> None:
    """A drawn table key its drawn kind does not read goes back to its default (a family draws
    every law for every seed, so that one seed's stream does not depend on its kinds)."""
    for (table, key), kinds in READ_BY.items():
        spec = data.get(table)
        if isinstance(spec, dict) and spec.get("kind", getattr(base, table).kind) not in kinds and key in spec:
            spec[key] = getattr(type(getattr(base, table))(), key)
            if isinstance(spec[key], tuple):
                spec[key] = list(spec[key])


def _obstacles(gen: Mapping[str, Any], s, stream: _Stream) -> list[dict]:
    """The obstacles of a drawn scenario ``s``: ``count`` of them, each near a random arm's tool
    target (``anchor = "tool"``, the default) or the reference's centre (``"center"``) plus ``offset``."""
    from ..sim.robots import get_robot
    from .trajectory import Reference, base_transforms, formation_offsets

    robot = get_robot(s.robot)
    bases = base_transforms(s, robot)
    offsets, centroid = formation_offsets(s, robot, bases)
    centre, _ = Reference(s.reference, centroid)(0.0)
    out = []
    for _ in range(int(_draw_law(gen.get("count", 1), stream))):
        shape = _draw_law(gen.get("shape", "sphere"), stream)
        size = float(_draw_law(gen.get("size", 0.05), stream))
        motion = _draw_law(gen.get("motion", "static"), stream)
        radius = float(_draw_law(gen.get("radius", 0.1), stream))
        period = float(_draw_law(gen.get("period", 10.0), stream))
        arm = stream.below(s.num_arms)
        offset = [float(_draw_law(v, stream)) for v in gen.get("offset", [0.0, 0.0, 0.0])]
        anchor = centre if gen.get("anchor", "tool") == "center" else centre + offsets[arm]
        ob = {"shape": shape, "size": [size] if shape == "sphere" else [size] * 3,
              "position": [float(v) for v in np.asarray(anchor) + np.asarray(offset)], "motion": motion}
        if motion == "circle":
            ob.update(radius=radius, period=period)
        out.append(ob)
    return out


def _events(gens: tuple[Mapping[str, Any], ...], s, stream: _Stream) -> list[dict]:
    """The events of a drawn scenario ``s``: each generator fires with its ``probability``; ``arm``
    and ``edge`` may name a random one (``"any"``, ``"uninformed"``; ``"graph"``); ``duration``
    [s] schedules the undoing event (``link_up``, the scenario's own channel back) that long after."""
    from .topology import build_graph

    t = s.topology
    edges = sorted(build_graph(t.kind, s.num_arms, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub).graph.edges)
    out = []
    for gen in gens:
        fires = stream.unit() < float(gen.get("probability", 1.0))
        ev = {k: _draw_law(v, stream) for k, v in gen.items() if k not in ("probability", "duration")}
        duration = _draw_law(gen.get("duration"), stream)
        arm_u, edge_u = stream.unit(), stream.unit()
        if isinstance(ev.get("channel"), Mapping):
            ev["channel"] = {k: _draw_law(v, stream) for k, v in ev["channel"].items()}
        if not fires:
            continue
        if isinstance(ev.get("arm"), str):
            ev["arm"] = _Deferred("arm", ev["arm"], (arm_u,)).resolve(s.num_arms, {"informed": list(s.informed)})
        ev = {k: v.resolve(s.num_arms, {"informed": list(s.informed)}) if isinstance(v, _Deferred) else v for k, v in ev.items()}
        if ev.get("edge") == "graph":
            ev["edge"] = list(edges[min(int(edge_u * len(edges)), len(edges) - 1)])
        for key in ("step",):
            if key in ev:
                ev[key] = int(ev[key])
        out.append(ev)
        if duration is not None:
            end = {"time": float(ev["time"]) + float(duration)} if "time" in ev else {"step": int(ev["step"] + round(float(duration) / s.dt))}
            if ev["kind"] == "link_down":
                out.append({"kind": "link_up", "edge": ev["edge"], **end})
            elif ev["kind"] == "channel":
                from dataclasses import asdict

                out.append({"kind": "channel", "channel": asdict(s.channel), **end})
    return out


# --- reading a family file --------------------------------------------------------------------

def load_family(name_or_path: str | Path) -> Family:
    """A bundled family by name (``"channel"``) or a family file by path, validated."""
    text = str(name_or_path)
    path = Path(text)
    if not (text.endswith(".toml") or path.is_file()):
        path = family_dir() / f"{text}.toml"
        if not path.is_file():
            names = list_families()
            raise ScenarioError(f"unknown scenario family {text!r}{nearest(text, names)}; bundled families are {names}, "
                                "or pass a path to a family .toml file")
    if not path.is_file():
        raise ScenarioError(f"family file {str(path)!r} does not exist")
    stat = path.stat()
    return _cached(str(path.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=32)
def _cached(path: str, mtime_ns: int, size: int) -> Family:
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"family file {path!r} is not valid TOML: {e}") from None
    return _parse(data, path)


def _fail(path: str, message: str) -> ScenarioError:
    return ScenarioError(f"family file {path!r}: {message}")


def _parse(data: dict, path: str) -> Family:
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise _fail(path, f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(f'{k!r}{nearest(k, TOP_KEYS)}' for k in unknown)}; "
                          f"valid keys are {list(TOP_KEYS)}")
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name or ":" in name:
        raise _fail(path, f"name = {name!r} must be a non-empty string without ':'")
    base = data.get("base")
    if not isinstance(base, str):
        raise _fail(path, f"base = {base!r}: give the base scenario, a bundled name or a path relative to the family file")
    if base.endswith(".toml") and not Path(base).is_absolute():
        base = str((Path(path).parent / base).resolve())
    splits = data.get("splits")
    if not isinstance(splits, dict) or set(splits) != {"test", "train_from"}:
        raise _fail(path, f"[splits] = {splits!r}: expected test = [seeds...] (the published test split) and train_from = N "
                          "(the train split: every seed from N on)")
    test, train_from = splits["test"], splits["train_from"]
    if not (isinstance(test, list) and test and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in test)):
        raise _fail(path, f"splits.test = {test!r} must list whole numbers >= 0")
    if len(set(test)) != len(test):
        raise _fail(path, f"splits.test lists {sorted({s for s in test if test.count(s) > 1})} more than once")
    if not isinstance(train_from, int) or isinstance(train_from, bool) or train_from <= max(test):
        raise _fail(path, f"splits.train_from = {train_from!r} must be a whole number above every test seed (the largest is "
                          f"{max(test)}), so that the splits are disjoint")
    laws = data.get("laws", {})
    if not isinstance(laws, dict):
        raise _fail(path, f"[laws] must be a table of scenario keys; got {laws!r}")
    for key, law in laws.items():
        _check_law(path, f"laws.{key}", law)
    obstacles = data.get("obstacles")
    if obstacles is not None:
        _check_table(path, "obstacles", obstacles, OBSTACLE_KEYS)
    events = data.get("events", [])
    if not isinstance(events, list):
        raise _fail(path, "events must be an array of tables ([[events]])")
    for k, ev in enumerate(events):
        _check_table(path, f"events[{k}]", ev, EVENT_KEYS)
        p = ev.get("probability", 1.0)
        if not isinstance(p, (int, float)) or isinstance(p, bool) or not 0.0 <= p <= 1.0:
            raise _fail(path, f"events[{k}].probability = {p!r} must be a probability in [0, 1]")
        if "kind" not in ev:
            raise _fail(path, f"events[{k}] needs a kind (an event kind of the scenario schema)")
    tags = data.get("tags", [])
    if not (isinstance(tags, list) and all(isinstance(t, str) for t in tags)):
        raise _fail(path, f"tags = {tags!r} must be a list of strings")
    version = data.get("version", 0)
    if not isinstance(version, int) or isinstance(version, bool) or version < 0:
        raise _fail(path, f"version = {version!r} must be a whole number >= 0")
    return Family(name, version, str(data.get("description", "")), tuple(tags), base, tuple(test), train_from, laws,
                  obstacles, tuple(events), path)


def _check_table(path: str, where: str, table: Any, keys: tuple[str, ...]) -> None:
    if not isinstance(table, dict):
        raise _fail(path, f"{where} must be a table; got {table!r}")
    unknown = sorted(set(table) - set(keys))
    if unknown:
        raise _fail(path, f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(f'{k!r}{nearest(k, keys)}' for k in unknown)} "
                          f"in {where}; valid keys are {list(keys)}")
    for key, law in table.items():
        if key == "channel" and isinstance(law, dict) and not any(k in LAWS for k in law):
            for k, v in law.items():
                _check_law(path, f"{where}.channel.{k}", v)
        elif key == "offset" and isinstance(law, list):
            for i, v in enumerate(law):
                _check_law(path, f"{where}.offset[{i}]", v)
        elif key != "probability":
            _check_law(path, f"{where}.{key}", law)


def _check_law(path: str, where: str, law: Any) -> None:
    """A law's shape and ranges (a value that is no law is the scenario validation's to judge)."""
    if not isinstance(law, dict):
        return
    kinds = [k for k in law if k in LAWS]
    if len(kinds) != 1:
        unknown = [k for k in law if k not in LAWS and k not in _OPTIONS]
        hint = f": {unknown[0]!r} is no law{nearest(unknown[0], LAWS)}" if unknown else ""
        raise _fail(path, f"{where} = {law!r}{hint}; a law is a table with one of {list(LAWS)} "
                          f"({'; '.join(f'{k} = {v}' for k, v in LAWS.items())})")
    kind = kinds[0]
    extra = sorted(set(law) - {kind} - {o for o, owner in _OPTIONS.items() if kind in (owner if isinstance(owner, tuple) else (owner,))})
    if extra:
        raise _fail(path, f"{where}: {extra} mean nothing for a {kind!r} law (weights go with choice, per_arm with uniform, "
                          "log_uniform and int)")
    spec = law[kind]
    if kind in ("uniform", "log_uniform", "int", "subset"):
        number = int if kind in ("int", "subset") else (int, float)
        if not (isinstance(spec, list) and len(spec) == 2 and all(isinstance(v, number) and not isinstance(v, bool) for v in spec)
                and spec[0] <= spec[1]):
            raise _fail(path, f"{where}: {kind} = {spec!r}; expected [lo, hi] with lo <= hi"
                              f"{' (whole numbers)' if number is int else ''}")
        if kind == "log_uniform" and spec[0] <= 0:
            raise _fail(path, f"{where}: log_uniform = {spec!r} needs lo > 0")
        if kind == "subset" and spec[0] < 1:
            raise _fail(path, f"{where}: subset = {spec!r} needs at least one arm (k_lo >= 1)")
    elif kind == "choice":
        if not (isinstance(spec, list) and spec):
            raise _fail(path, f"{where}: choice = {spec!r}; expected a non-empty list of values")
        weights = law.get("weights")
        if weights is not None and not (isinstance(weights, list) and len(weights) == len(spec)
                                        and all(isinstance(w, (int, float)) and w >= 0 for w in weights) and sum(weights) > 0):
            raise _fail(path, f"{where}: weights = {weights!r}; expected {len(spec)} numbers >= 0, not all 0")
    elif spec not in ("any", "uninformed"):
        raise _fail(path, f"{where}: arm = {spec!r}; expected 'any' or 'uninformed'")
