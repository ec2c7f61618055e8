"""A graph policy: permutation-invariant over an arm's neighbours, for any degree and any number of arms.

The observation's neighbour blocks (``neighbor_*`` in the layout, one entry or three per slot)
go through one encoder shared by every slot; the encoded slots are pooled by the neighbour mask
(masked mean and masked max); the pool is concatenated with the arm's own columns and fed to
the actor's and the critic's heads. No weight depends on the slot count, so weights trained
with 6 slots act on an env with 8, or on a 100-arm team.

:class:`GraphExtractor` is the SB3 features extractor (``policy_kwargs=dict(features_extractor_class=
GraphExtractor, features_extractor_kwargs=dict(layout=...))``); :class:`GraphActor` is the
deterministic actor a data-only checkpoint rebuilds for the target env's layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from ..errors import PolicyError

__all__ = ["ACTIVATIONS", "GraphActor", "GraphEncoder", "GraphExtractor", "Structure", "actor_layout", "structure"]

#: the per-slot fields' prefix in the observation layout
PREFIX = "neighbor_"
#: the mask field (1 where a slot holds a neighbour)
MASK = "neighbor_mask"
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


@dataclass(frozen=True)
class Structure:
    """What the weights depend on in a layout: the own fields (name, width) and the per-slot
    fields (name, width per slot), in layout order; ``slots``, which they do not depend on."""

    own: tuple[tuple[str, int], ...]
    per_slot: tuple[tuple[str, int], ...]
    slots: int

    @property
    def own_width(self) -> int:
        return sum(w for _, w in self.own)

    @property
    def slot_width(self) -> int:
        return sum(w for _, w in self.per_slot)


def _spans(layout) -> list[tuple[str, int, int]]:
    out = []
    for name, s in layout.items():
        start, stop = (s.start, s.stop) if isinstance(s, slice) else (int(s[0]), int(s[1]))
        out.append((name, start, stop))
    return sorted(out, key=lambda t: t[1])


def structure(layout) -> Structure:
    """The :class:`Structure` of a layout (name → slice, or name → [start, stop])."""
    spans = _spans(layout)
    width = {name: stop - start for name, start, stop in spans}
    if MASK not in width or width[MASK] < 1:
        raise PolicyError(f"a graph policy reads the layout's {MASK!r}; this layout has fields {list(width)}")
    slots = width[MASK]
    per_slot = []
    for name, start, stop in spans:
        if name.startswith(PREFIX):
            if (stop - start) % slots:
                raise PolicyError(f"layout field {name!r} has {stop - start} columns, not a multiple of the {slots} neighbour slots")
            per_slot.append((name, (stop - start) // slots))
    own = tuple((name, stop - start) for name, start, stop in spans if not name.startswith(PREFIX))
    return Structure(own, tuple(per_slot), slots)


def _indices(layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Own columns (own_width,), per-slot columns (slots, slot_width), mask columns (slots,)."""
    spans, st = _spans(layout), structure(layout)
    own = np.concatenate([np.arange(a, b) for name, a, b in spans if not name.startswith(PREFIX)]).astype(np.int64)
    per = [np.arange(a, b).reshape(st.slots, -1) for name, a, b in spans if name.startswith(PREFIX)]
    mask = next(np.arange(a, b) for name, a, b in spans if name == MASK)
    return own, np.concatenate(per, axis=1).astype(np.int64), mask.astype(np.int64)


def mlp(width: int, hidden: list[int], activation) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    return nn.Sequential(*layers)


class GraphEncoder(nn.Module):
    """(B, obs) → (B, own + 2·encoder[-1]): the arm's own columns, then the masked mean and the
    masked max over its neighbour slots of one shared encoder (zeros without a neighbour).

    The column indices are buffers that are not saved (``persistent=False``): the state dict
    holds the encoder's weights only, which no slot count shapes."""

    def __init__(self, layout, encoder: list[int], activation: str = "tanh"):
        super().__init__()
        self.structure = structure(layout)
        own, per, mask = _indices(layout)
        self.register_buffer("own_cols", torch.as_tensor(own), persistent=False)
        self.register_buffer("slot_cols", torch.as_tensor(per), persistent=False)
        self.register_buffer("mask_cols", torch.as_tensor(mask), persistent=False)
        self.encoder = mlp(self.structure.slot_width, list(encoder), ACTIVATIONS[activation])
        self.out_dim = self.structure.own_width + 2 * int(encoder[-1])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        own = obs[..., self.own_cols]
        h = self.encoder(obs[..., self.slot_cols])  # (B, slots, E): every slot through the same weights
        mask = (obs[..., self.mask_cols] > 0.5).unsqueeze(-1)
        count = mask.sum(-2)
        mean = (h * mask).sum(-2) / count.clamp(min=1)
        top = h.masked_fill(~mask, float("-inf")).amax(-2)
        top = torch.where(count > 0, top, torch.zeros_like(top))
        return torch.cat([own, mean, top], dim=-1)


class GraphExtractor(BaseFeaturesExtractor):
    """SB3's features extractor of the graph policy: :class:`GraphEncoder` on the observation's
    first ``width(layout)`` columns; the columns after them (a centralised critic's team state)
    pass through unchanged."""

    def __init__(self, observation_space: spaces.Box, layout: dict, encoder: list[int] = (64, 64), activation: str = "tanh"):
        width = max(stop for _, _, stop in _spans(layout))
        tail = int(observation_space.shape[0]) - width
        if tail < 0:
            raise PolicyError(f"the graph layout spans {width} columns; the observation has {observation_space.shape[0]}")
        graph = GraphEncoder(layout, list(encoder), activation)
        super().__init__(observation_space, graph.out_dim + tail)
        self.graph, self.width, self.graph_dim = graph, width, graph.out_dim
        self.layout = {k: [int(a), int(b)] for k, a, b in _spans(layout)}
        self.encoder_widths, self.activation = [int(e) for e in encoder], activation

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        out = self.graph(observations[..., : self.width])
        if observations.shape[-1] == self.width:
            return out
        return torch.cat([out, observations[..., self.width :]], dim=-1)


class GraphActor(nn.Module):
    """The deterministic actor of a graph checkpoint: encoder, hidden layers, action head."""

    def __init__(self, layout, encoder: list[int], hidden: list[int], action_dim: int, activation: str = "tanh"):
        super().__init__()
        self.graph = GraphEncoder(layout, encoder, activation)
        self.hidden = mlp(self.graph.out_dim, list(hidden), ACTIVATIONS[activation])
        self.action = nn.Linear(hidden[-1] if hidden else self.graph.out_dim, action_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.action(self.hidden(self.graph(obs)))

    def load_tensors(self, tensors: dict[str, np.ndarray]) -> None:
        """The checkpoint's ``encoder.K.*``, ``hidden.K.*`` and ``action.*`` tensors."""
        state = {}
        for prefix, name, seq in (("encoder", "graph.encoder", self.graph.encoder), ("hidden", "hidden", self.hidden)):
            for k, i in enumerate(i for i, m in enumerate(seq) if isinstance(m, nn.Linear)):
                state[f"{name}.{i}.weight"] = torch.as_tensor(tensors[f"{prefix}.{k}.weight"])
                state[f"{name}.{i}.bias"] = torch.as_tensor(tensors[f"{prefix}.{k}.bias"])
        state["action.weight"], state["action.bias"] = torch.as_tensor(tensors["action.weight"]), torch.as_tensor(tensors["action.bias"])
        self.load_state_dict(state)

    def predictor(self):
        """(k, obs) numpy → (k, act) in [−1, 1]: the mean action clipped, as SB3's ``predict``."""
        self.eval()

        def predict(batch: np.ndarray) -> np.ndarray:
            # one torch thread: on rows this small, more threads only wait for each other (12x
            # slower with 2 threads on 2 busy cores); the caller's setting is restored
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                with torch.inference_mode():
                    out = self(torch.as_tensor(np.asarray(batch, dtype=np.float32))).numpy()
            finally:
                torch.set_num_threads(threads)
            return np.clip(out, -1.0, 1.0)

        return predict


def linear_tensors(seq: nn.Sequential, prefix: str) -> dict[str, np.ndarray]:
    """``{prefix}.K.weight/bias`` of the K-th Linear of ``seq`` (as float32 numpy)."""
    out = {}
    for k, m in enumerate(x for x in seq if isinstance(x, nn.Linear)):
        out[f"{prefix}.{k}.weight"] = m.weight.detach().cpu().numpy().astype(np.float32)
        out[f"{prefix}.{k}.bias"] = m.bias.detach().cpu().numpy().astype(np.float32)
    return out


def actor_layout(vec) -> dict[str, list[int]]:
    """The layout of what a residual (or scratch) policy on ``vec`` observes: the env's
    observation (:func:`coop_marl.views.observation.layout`) then the base command (and the
    send entries), as :class:`~coop_marl.learning.wrappers.ResidualAdapter` appends them; checked
    against the vector env's width."""
    from ..sim.robots import get_robot
    from ..views.observation import layout
    from .vector import neighbor_slots

    m, slots = get_robot(vec.scenario.robot).dof, neighbor_slots(vec.scenario)
    lay = layout(m, slots)
    end = max(s.stop for s in lay.values())
    lay["base_command"] = slice(end, end + m)
    end += m
    if getattr(vec, "send", False):
        lay |= {"neighbor_age": slice(end, end + slots), "since_sent": slice(end + slots, end + slots + 1),
                "message_drift": slice(end + slots + 1, end + slots + 2)}
        end += slots + 2
    if end != vec.actor_dim:
        raise PolicyError(f"the graph policy's layout spans {end} columns; this vector env's arms observe {vec.actor_dim} "
                          f"(mode {vec.mode!r}): a graph policy reads a residual's or a from-scratch policy's observation")
    return {k: [s.start, s.stop] for k, s in lay.items()}
