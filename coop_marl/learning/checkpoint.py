"""Checkpoints that are data: a learned policy's weights in safetensors, all else in JSON.

    <run>/policy.json          format, architecture, spaces, robot and neighbour slots, residual
                               mode/base/scale/space (joint or null; absent: joint), send (the
                               action's send entry; absent: none), provenance
    <run>/policy.safetensors   the actor's float32 tensors: ``hidden.K.weight``/``hidden.K.bias``
                               for each hidden layer K, ``action.weight``/``action.bias``, ``log_std``;
                               a graph policy also ``encoder.K.weight``/``encoder.K.bias``, its
                               per-neighbour encoder, and ``policy.json`` its ``layout``

A graph policy's architecture (``kind = "graph"``, :mod:`coop_marl.learning.graph`) names the
layout's own fields and per-slot fields with their widths; no tensor depends on the slot count,
so loading rebuilds the network for the target env's layout, any neighbour slots.

Loading one never runs code from the file: JSON and safetensors hold numbers and strings only,
and the network is rebuilt here from the declared architecture (an MLP) after every tensor's
shape, dtype and finiteness has been checked against it and against the env's spaces. SB3 zips
(``model.zip``, kept beside for resuming training) and RLlib checkpoints are pickles: unpickling
runs whatever the file's author put in it, so evaluation refuses them unless the caller says it
trusts the file (``trust=True``, ``--trust-checkpoint``); ``coop-marl checkpoint convert``
turns a trusted SB3 checkpoint into this format.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..argtypes import output_folder
from ..errors import PolicyError

__all__ = ["FORMAT", "META_FILE", "WEIGHTS_FILE", "PolicyCheckpoint", "export_sb3", "find", "read", "robot_of"]

FORMAT = "coop_marl.policy/2"
#: what changed since each older format (why this package cannot read it)
_OLD_FORMATS = {"coop_marl.policy/1": "observations as wide as the training graph's largest degree, before the "
                                      "fixed neighbour slots of format 2; retrain it (coop-marl train)"}
META_FILE = "policy.json"
WEIGHTS_FILE = "policy.safetensors"
ACTIVATIONS = ("tanh", "relu")
MODES = ("residual", "scratch", "gate")
BASES = ("qp", "qp_observer", "qp_aware", "qp_event", "zero")


@dataclass(frozen=True, eq=False)
class PolicyCheckpoint:
    """A validated checkpoint: its metadata and its tensors (float32 numpy arrays)."""

    folder: Path
    meta: dict[str, Any]
    tensors: dict[str, np.ndarray]

    @property
    def observation_dim(self) -> int:
        return int(self.meta["observation_dim"])

    @property
    def action_dim(self) -> int:
        return int(self.meta["action_dim"])

    @property
    def is_graph(self) -> bool:
        return self.meta["architecture"]["kind"] == "graph"

    def actor(self, layout: dict | None = None):
        """The deterministic actor: (k, obs) → (k, act) in [−1, 1], the mean action clipped to
        the action box as SB3's ``predict`` does. An MLP runs in numpy (no torch needed); a graph
        policy is rebuilt in torch for ``layout`` (the target env's; default: the one it trained on)."""
        if self.is_graph:
            return self._graph_actor(layout)
        act = {"tanh": np.tanh, "relu": lambda h: np.maximum(h, 0.0)}[self.meta["architecture"]["activation"]]
        layers = [(self.tensors[f"hidden.{k}.weight"].T.copy(), self.tensors[f"hidden.{k}.bias"])
                  for k in range(len(self.meta["architecture"]["hidden"]))]
        head = (self.tensors["action.weight"].T.copy(), self.tensors["action.bias"])

        def predict(batch: np.ndarray) -> np.ndarray:
            h = np.asarray(batch, dtype=np.float32)
            for w, b in layers:
                h = act(h @ w + b)
            return np.clip(h @ head[0] + head[1], -1.0, 1.0)

        return predict


    def _graph_actor(self, layout: dict | None):
        from .graph import GraphActor, structure

        arch = self.meta["architecture"]
        layout = layout if layout is not None else self.meta["layout"]
        mine, theirs = structure(self.meta["layout"]), structure(layout)
        if (mine.own, mine.per_slot) != (theirs.own, theirs.per_slot):
            raise PolicyError(f"{self.folder}: a graph policy of own fields {list(mine.own)} and per-neighbour fields "
                              f"{list(mine.per_slot)}; this env observes {list(theirs.own)} and {list(theirs.per_slot)}: "
                              "evaluate it on an env of the same robot and observation fields")
        net = GraphActor(layout, arch["encoder"], arch["hidden"], self.action_dim, arch["activation"])
        net.load_tensors(self.tensors)
        return net.predictor()


def find(path: str | Path) -> tuple[str, Path]:
    """What ``path`` holds: ``("coop_marl", folder)``, ``("sb3", model.zip)``, ``("rllib", folder)``.

    Raises PolicyError when it is none of them.
    """
    p = Path(path)
    if p.is_file() and p.name in (META_FILE, WEIGHTS_FILE):
        p = p.parent
    if p.is_dir() and (p / META_FILE).is_file():
        return "coop_marl", p
    if p.is_file() and p.suffix == ".zip":
        return "sb3", p
    if p.is_dir() and (p / "model.zip").is_file():
        return "sb3", p / "model.zip"
    if p.is_dir() and (p / "coop_marl.json").is_file():
        return "rllib", p
    if not p.exists():
        raise PolicyError(f"checkpoint {str(path)!r} does not exist; pass a run folder holding {META_FILE} and {WEIGHTS_FILE}")
    raise PolicyError(f"checkpoint {str(path)!r} is not a coop_marl run folder: expected {META_FILE} and {WEIGHTS_FILE} in it")


def robot_of(path: str | Path) -> str | None:
    """The robot a checkpoint says it was trained on: ``robot`` in its ``policy.json``, or in the
    ``config.json`` of the run folder that holds an SB3 ``model.zip``; None when neither file says
    (a checkpoint that does not exist, an RLlib folder). Reads JSON only, never the weights."""
    p = Path(path)
    folder = p.parent if p.is_file() else p
    for name in (META_FILE, "config.json"):
        try:
            robot = json.loads((folder / name).read_text(encoding="utf-8")).get("robot")
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            continue
        if isinstance(robot, str):
            return robot
    return None


def read(folder: str | Path) -> PolicyCheckpoint:
    """Read and validate a checkpoint folder; every failure names the file and the field."""
    folder = Path(folder)
    meta_file, weights_file = folder / META_FILE, folder / WEIGHTS_FILE
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PolicyError(f"{meta_file}: not readable as JSON ({e})") from None
    _check_meta(meta, meta_file)
    _check_header(weights_file, meta)  # before anything is allocated for the tensors
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    try:
        tensors = load_file(str(weights_file))
    except (OSError, SafetensorError, ValueError) as e:
        raise PolicyError(f"{weights_file}: not a safetensors file ({e}); a checkpoint's weights must be safetensors") from None
    _check_tensors(tensors, meta, weights_file)
    return PolicyCheckpoint(folder, meta, tensors)


#: safetensors' dtype names as numpy names them (for messages)
_DTYPES = {"F64": "float64", "F32": "float32", "F16": "float16", "BF16": "bfloat16", "I64": "int64", "I32": "int32",
           "I16": "int16", "I8": "int8", "U8": "uint8", "BOOL": "bool"}
#: the most bytes a safetensors header may take (ours are a few hundred)
_MAX_HEADER = 1 << 20


def _check_header(path: Path, meta: dict) -> None:
    """The safetensors file's own header (8-byte little-endian length, then JSON) against the
    architecture ``meta`` declares, read without loading a tensor: every expected tensor there,
    float32, of its shape, its bytes inside the file and the tensors covering the data exactly.
    So a file that declares more than it holds, or other shapes, is refused before any
    allocation beyond the file's size."""
    def fail(msg: str):
        raise PolicyError(f"{path}: not a safetensors file of this checkpoint ({msg}); a checkpoint's weights must be the "
                          "safetensors file coop-marl wrote")

    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(8)
            if len(head) < 8:
                fail(f"{size} bytes, too short for a safetensors header")
            n = int.from_bytes(head, "little")
            if n > min(_MAX_HEADER, size - 8):
                fail(f"declares a header of {n} bytes in a file of {size}")
            header = json.loads(f.read(n).decode("utf-8"))
    except OSError as e:
        raise PolicyError(f"{path}: not readable ({e})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        fail(f"a garbled header ({e})")
    if not isinstance(header, dict):
        fail(f"a header of type {type(header).__name__}, not an object")
    header.pop("__metadata__", None)
    want = _expected_shapes(meta)
    missing, extra = sorted(set(want) - set(header)), sorted(set(header) - set(want))
    if missing or extra:
        raise PolicyError(f"{path}: tensors {sorted(header)} do not match the declared architecture "
                          f"(missing {missing}, unexpected {extra})")
    data, spans = size - 8 - n, []
    for name, shape in want.items():
        entry = header[name]
        if not isinstance(entry, dict) or entry.get("dtype") != "F32":
            got = entry.get("dtype") if isinstance(entry, dict) else entry
            raise PolicyError(f"{path}: tensor {name!r} has dtype {_DTYPES.get(got, got)}; expected float32")
        got = entry.get("shape")
        if not isinstance(got, list) or tuple(got) != shape:
            raise PolicyError(f"{path}: tensor {name!r} has shape {tuple(got) if isinstance(got, list) else got}; "
                              f"the architecture in {META_FILE} needs {shape}")
        span = entry.get("data_offsets")
        if (not isinstance(span, list) or len(span) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in span)
                or not 0 <= span[0] <= span[1] <= data or span[1] - span[0] != 4 * math.prod(shape)):
            fail(f"tensor {name!r} has data offsets {span}, not {4 * math.prod(shape)} bytes inside the file's {data}")
        spans.append(tuple(span))
    spans.sort()
    if spans[0][0] != 0 or spans[-1][1] != data or any(a[1] != b[0] for a, b in zip(spans, spans[1:])):
        fail("tensors that do not cover the data exactly (overlapping, gaps or trailing bytes)")


def _check_meta(meta: Any, where: Path) -> None:
    def fail(field: str, msg: str):
        raise PolicyError(f"{where}: field {field!r} {msg}")

    if not isinstance(meta, dict):
        raise PolicyError(f"{where}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT:
        why = _OLD_FORMATS.get(meta.get("format"))
        fail("format", f"is {meta.get('format')!r}; this package reads {FORMAT!r}" + (f" ({why})" if why else ""))
    if not isinstance(meta.get("robot"), str):
        fail("robot", f"is {meta.get('robot')!r}; expected the robot's name the policy was trained on (e.g. 'iiwa')")
    slots = meta.get("neighbor_slots")
    if not isinstance(slots, int) or isinstance(slots, bool) or slots < 1:
        fail("neighbor_slots", f"is {slots!r}; expected the observation's positive number of neighbour slots")
    if meta.get("mode") not in MODES:
        fail("mode", f"is {meta.get('mode')!r}; expected one of {list(MODES)}")
    if meta.get("base") not in BASES:
        fail("base", f"is {meta.get('base')!r}; expected one of {list(BASES)}")
    if meta.get("residual_space", "joint") not in ("joint", "null"):  # absent in checkpoints before it: "joint"
        fail("residual_space", f"is {meta.get('residual_space')!r}; expected 'joint' or 'null' (where the residual acts)")
    if not isinstance(meta.get("send", False), bool):  # absent in checkpoints before it: no send entry
        fail("send", f"is {meta.get('send')!r}; expected true or false (whether the action's last entry decides sending)")
    scale = meta.get("scale")
    if not isinstance(scale, (int, float)) or isinstance(scale, bool) or not (0.0 < scale <= 2.0):
        fail("scale", f"is {scale!r}; expected a number in (0, 2]")
    for key in ("observation_dim", "action_dim"):
        v = meta.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            fail(key, f"is {v!r}; expected a positive integer")
    arch = meta.get("architecture")
    if not isinstance(arch, dict) or arch.get("kind") not in ("mlp", "graph"):
        fail("architecture", f"is {arch!r}; expected {{'kind': 'mlp' or 'graph', 'hidden': [...], 'activation': ...}}")
    if arch["kind"] == "graph":
        _check_graph(meta, fail)
    hidden = arch.get("hidden")
    if not isinstance(hidden, list) or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden):
        fail("architecture.hidden", f"is {hidden!r}; expected a list of positive layer widths")
    if arch.get("activation") not in ACTIVATIONS:
        fail("architecture.activation", f"is {arch.get('activation')!r}; expected one of {list(ACTIVATIONS)}")


def _check_graph(meta: dict, fail) -> None:
    """A graph policy's ``layout`` (name → [start, stop], tiling the observation) and encoder widths."""
    arch, lay = meta["architecture"], meta.get("layout")
    enc = arch.get("encoder")
    if not isinstance(enc, list) or not enc or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in enc):
        fail("architecture.encoder", f"is {enc!r}; expected a non-empty list of positive layer widths")
    if (not isinstance(lay, dict) or not all(isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool)
                                                                                         for x in v) for v in lay.values())):
        fail("layout", f"is {lay!r}; expected the observation's fields as name → [start, stop]")
    spans = sorted(lay.values())
    if not spans or spans[0][0] != 0 or any(a[1] != b[0] or a[0] >= a[1] for a, b in zip(spans, spans[1:])) \
            or spans[-1][1] != meta["observation_dim"] or spans[-1][0] >= spans[-1][1]:
        fail("layout", f"does not tile the {meta['observation_dim']} observation columns")
    mask = lay.get("neighbor_mask")
    if mask is None or mask[1] - mask[0] != meta["neighbor_slots"]:
        fail("layout", f"has no 'neighbor_mask' of the {meta['neighbor_slots']} neighbour slots")
    slots = meta["neighbor_slots"]
    bad = [k for k, (a, b) in lay.items() if k.startswith("neighbor_") and (b - a) % slots]
    if bad:
        fail("layout", f"fields {bad} are not a whole number of columns per neighbour slot")


def _graph_widths(meta: dict) -> tuple[int, int]:
    """A graph policy's per-slot input width and its first hidden layer's input width."""
    slots, lay = meta["neighbor_slots"], meta["layout"]
    per_slot = sum((b - a) // slots for k, (a, b) in lay.items() if k.startswith("neighbor_"))
    own = sum(b - a for k, (a, b) in lay.items() if not k.startswith("neighbor_"))
    return per_slot, own + 2 * meta["architecture"]["encoder"][-1]


def _expected_shapes(meta: dict) -> dict[str, tuple[int, ...]]:
    widths = [meta["observation_dim"], *meta["architecture"]["hidden"]]
    shapes = {}
    if meta["architecture"]["kind"] == "graph":
        per_slot, widths[0] = _graph_widths(meta)
        enc = [per_slot, *meta["architecture"]["encoder"]]
        for k in range(len(enc) - 1):
            shapes[f"encoder.{k}.weight"] = (enc[k + 1], enc[k])
            shapes[f"encoder.{k}.bias"] = (enc[k + 1],)
    for k in range(len(widths) - 1):
        shapes[f"hidden.{k}.weight"] = (widths[k + 1], widths[k])
        shapes[f"hidden.{k}.bias"] = (widths[k + 1],)
    shapes["action.weight"] = (meta["action_dim"], widths[-1])
    shapes["action.bias"] = (meta["action_dim"],)
    shapes["log_std"] = (meta["action_dim"],)
    return shapes


def _check_tensors(tensors: dict[str, np.ndarray], meta: dict, where: Path) -> None:
    want = _expected_shapes(meta)
    missing, extra = sorted(set(want) - set(tensors)), sorted(set(tensors) - set(want))
    if missing or extra:
        raise PolicyError(f"{where}: tensors {sorted(tensors)} do not match the declared architecture "
                          f"(missing {missing}, unexpected {extra})")
    for name, shape in want.items():
        t = tensors[name]
        if t.dtype != np.float32:
            raise PolicyError(f"{where}: tensor {name!r} has dtype {t.dtype}; expected float32")
        if t.shape != shape:
            raise PolicyError(f"{where}: tensor {name!r} has shape {t.shape}; the architecture in {META_FILE} needs {shape}")
        if not np.all(np.isfinite(t)):
            raise PolicyError(f"{where}: tensor {name!r} holds non-finite values")


def export_sb3(model, folder: str | Path, config: dict) -> Path:
    """Write an SB3 PPO ``MlpPolicy``'s actor as ``policy.safetensors`` + ``policy.json``.

    ``config`` must hold ``mode``, ``base`` (or none for a residual on ``qp``), ``scale``,
    ``robot`` and ``neighbor_slots``; everything in it is kept as provenance. Returns the folder.
    """
    from safetensors.numpy import save_file

    missing = [k for k in ("mode", "robot", "neighbor_slots") if k not in config]
    if missing:
        raise PolicyError(f"the run's config has no {missing}: it predates format 2 (observations with fixed neighbour "
                          "slots) or was not written by coop-marl train; retrain it with coop-marl train")
    folder = output_folder(folder, "out")
    pol = model.policy
    sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in pol.state_dict().items()}
    linear = sorted({int(k.split(".")[2]) for k in sd if k.startswith("mlp_extractor.policy_net.") and k.endswith(".weight")})
    tensors = {}
    for k, idx in enumerate(linear):
        tensors[f"hidden.{k}.weight"] = sd[f"mlp_extractor.policy_net.{idx}.weight"]
        tensors[f"hidden.{k}.bias"] = sd[f"mlp_extractor.policy_net.{idx}.bias"]
    tensors["action.weight"], tensors["action.bias"] = sd["action_net.weight"], sd["action_net.bias"]
    tensors["log_std"] = sd["log_std"]
    act = type(pol.activation_fn()).__name__.lower()
    mode = config["mode"]
    graph = getattr(pol.pi_features_extractor, "graph", None)  # coop_marl.learning.graph.GraphExtractor
    if graph is not None:
        from .graph import linear_tensors

        ext = pol.pi_features_extractor
        tensors |= linear_tensors(graph.encoder, "encoder")
        observation_dim = ext.width
        architecture = {"kind": "graph", "encoder": list(ext.encoder_widths), "pool": ["mean", "max"],
                        "own": [list(f) for f in graph.structure.own], "per_slot": [list(f) for f in graph.structure.per_slot],
                        "hidden": [int(tensors[f"hidden.{k}.bias"].shape[0]) for k in range(len(linear))], "activation": act}
    else:
        # the actor's input: the observation, or its first columns under a centralised critic
        observation_dim = int(tensors["hidden.0.weight"].shape[1]) if linear else int(model.observation_space.shape[0])
        architecture = {"kind": "mlp", "hidden": [int(tensors[f"hidden.{k}.bias"].shape[0]) for k in range(len(linear))],
                        "activation": act}
    meta = {
        "format": FORMAT,
        "mode": mode,
        "base": config.get("base") or ("qp" if mode == "residual" else "zero"),
        "scale": 1.0 if mode == "scratch" else float(config["scale"]),
        "residual_space": config.get("residual_space", "joint"),
        **({"send": True} if config.get("send") else {}),
        "robot": config["robot"],
        "neighbor_slots": int(config["neighbor_slots"]),
        "observation_dim": observation_dim,
        "action_dim": int(model.action_space.shape[0]),
        "architecture": architecture,
        **({"layout": pol.pi_features_extractor.layout} if graph is not None else {}),
        "provenance": {k: v for k, v in config.items() if _jsonable(v)},
    }
    _check_meta(meta, folder / META_FILE)
    _check_tensors(tensors, meta, folder / WEIGHTS_FILE)
    save_file(tensors, str(folder / WEIGHTS_FILE))
    (folder / META_FILE).write_text(json.dumps(meta, indent=1), encoding="utf-8")
    return folder


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v)
    except (TypeError, ValueError):
        return False
    return not (isinstance(v, float) and not math.isfinite(v))
