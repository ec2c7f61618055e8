"""The scenario file's schema, generated from the dataclasses that validate it.

    coop-marl scenario schema            # Markdown: every table and key, type, default, meaning
    coop-marl scenario schema --json     # JSON Schema (draft 2020-12) for TOML editors
    coop-marl scenario show ring4        # the resolved scenario, every default filled in

Descriptions come from the dataclasses' docstrings, so the schema cannot drift from the code.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

from .scenario import READ_BY, Scenario

__all__ = ["json_schema", "markdown"]


def _json_type(tp: Any) -> dict:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _object(tp)
    if origin in (Union, types.UnionType):
        options = [_json_type(a) for a in get_args(tp) if a is not type(None)]
        nullable = type(None) in get_args(tp)
        out = options[0] if len(options) == 1 else {"anyOf": options}
        return {**out, "description": "optional (leave out for the default)"} if nullable else out
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _json_type(args[0])}
        return {"type": "array", "prefixItems": [_json_type(a) for a in args], "minItems": len(args), "maxItems": len(args)}
    return {float: {"type": "number"}, int: {"type": "integer"}, bool: {"type": "boolean"}, str: {"type": "string"}}[tp]


def _object(cls) -> dict:
    hints = typing.get_type_hints(cls)
    props = {}
    for f in dataclasses.fields(cls):
        if f.name == "source":
            continue
        prop = _json_type(hints[f.name])
        default = _default(f)
        if default is not dataclasses.MISSING and not dataclasses.is_dataclass(default):
            prop["default"] = list(default) if isinstance(default, tuple) else default
        props[f.name] = prop
    return {"type": "object", "description": inspect.cleandoc(cls.__doc__ or ""), "properties": props, "additionalProperties": False}


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return dataclasses.MISSING


def json_schema() -> dict:
    """The JSON Schema of a scenario file (TOML maps onto it one to one)."""
    schema = _object(Scenario)
    schema.update({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "coop_marl scenario"})
    return schema


def markdown() -> str:
    """Every table and key of a scenario file: type, default, and the table's documentation."""
    lines = ["# coop_marl scenario files", "",
             "One TOML file a scenario; unknown keys are errors. Units are SI (m, rad, s); the world frame has z up,",
             "the layout is centred on the origin. Keys and defaults below are generated from the code.", ""]

    def table(cls, name: str) -> None:
        hints = typing.get_type_hints(cls)
        kinds = {key: k for (t, key), k in READ_BY.items() if f"[{t}]" == name}  # the keys only some kinds read
        head = "| key | type | default | read by kind |\n|---|---|---|---|" if kinds else "| key | type | default |\n|---|---|---|"
        lines.extend([f"## `{name}`", "", inspect.cleandoc(cls.__doc__ or ""), "", head])
        nested = []
        for f in dataclasses.fields(cls):
            if f.name == "source":
                continue
            tp = hints[f.name]
            inner = get_args(tp)[0] if get_origin(tp) is tuple and dataclasses.is_dataclass(get_args(tp)[0]) else tp
            if dataclasses.is_dataclass(inner):
                nested.append((inner, f"[{f.name}]" if inner is tp else f"[[{f.name}]]"))
                continue
            default = _default(f)
            shown = "required" if default is dataclasses.MISSING else json.dumps(list(default) if isinstance(default, tuple) else default)
            row = f"| `{f.name}` | {_type_text(tp)} | {shown} |"
            if kinds:
                row += " – |" if f.name == "kind" else f" {', '.join(f'`{k}`' for k in kinds.get(f.name, ())) or 'every'} |"
            lines.append(row)
        lines.append("")
        for cls2, name2 in nested:
            table(cls2, name2)

    table(Scenario, "top level")
    lines += family_markdown()
    from ..sim.robots import ROBOTS, get_robot

    lines += ["## robots", "", "`robot` is one of these; each arm's tool faces the layout's forward direction at `home`.", "",
              "| robot | joints | reach [m] | joint velocity limits [rad/s] |", "|---|---:|---:|---|"]
    for name in sorted(ROBOTS):
        r = get_robot(name)
        lines.append(f"| `{name}` | {r.dof} | {r.reach:.2f} | {', '.join(f'{v:g}' for v in r.velocity_array)} |")
    return "\n".join(lines)


def family_markdown() -> list[str]:
    """The family file's keys and laws (:mod:`coop_marl.task.family`), from the tables that module validates with."""
    from .family import ATTEMPTS, EVENT_KEYS, LAWS, OBSTACLE_KEYS, TOP_KEYS

    return ["## family files (`envs/families/*.toml`)", "",
            "A family is a distribution over scenarios: a base scenario, laws for the keys that vary, generators of "
            "obstacles and events, and its splits. `family:seed` names one drawn, validated scenario (`coop-marl scenario "
            f"show channel:17`); a draw that fails validation is drawn again, up to {ATTEMPTS} attempts. Top-level keys: "
            + ", ".join(f"`{k}`" for k in TOP_KEYS) + ".", "",
            "| key | what |", "|---|---|",
            "| `base` | the base scenario: a bundled name, or a path relative to the family file |",
            "| `[splits]` | `test` = the published test seeds (never trained on); `train_from` = N: the train split is every seed from N on |",
            "| `[laws]` | a dotted scenario key (`num_arms`, `channel.delay`, `reference.period`, ...) = a literal or a law |",
            "| `[obstacles]` | " + ", ".join(f"`{k}`" for k in OBSTACLE_KEYS) + ": `count` obstacles, each at a random arm's tool "
            "target (`anchor = \"tool\"`) or the reference's centre (`\"center\"`) plus `offset` |",
            "| `[[events]]` | " + ", ".join(f"`{k}`" for k in EVENT_KEYS) + ": an event of the scenario schema drawn with "
            "`probability`; `arm = \"any\"`/`\"uninformed\"`, `edge = \"graph\"` (a random link); `duration` [s] adds the undoing event |",
            "", "| law | draws |", "|---|---|",
            *(f"| `{{ {k} = ... }}` | {v} |" for k, v in LAWS.items()),
            "", "Options: `weights = [...]` with `choice`; `per_arm = true` with `uniform`, `log_uniform` and `int` multiplies "
            "the value by the drawn arm count. A drawn table key its drawn kind does not read keeps its default.", ""]


def _type_text(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " \\| ".join(json.dumps(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_text(a) for a in get_args(tp) if a is not type(None)) + " (optional)"
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_text(args[0])}"
        return f"[{', '.join(_type_text(a) for a in args)}]"
    return getattr(tp, "__name__", str(tp))
