"""The record every learned baseline is: what ``coop-marl train``, ``policies.make``, the CLI, the
leaderboard and the checkpoint code read about an algorithm.

An algorithm is one :class:`Algorithm` passed to :func:`register` in a module of this package
(every module here is imported with it), plus its ``[name]`` section in ``hyperparams.toml``
(``docs/extending.md``). Importing a module here must stay cheap: the model factories import
their RL library when they are called.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

from ...errors import CoopMarlError, nearest
from .. import checkpoint

__all__ = ["ALGORITHMS", "CHOICES", "COMMON_KEYS", "INERT", "ZERO_OK", "Algorithm", "get", "register", "training_scenario"]

#: the hyper-parameters every algorithm has (the vector env's and the run's), with their types;
#: ``scale`` is α, the residual's reach as a fraction of the velocity limits (1 from scratch)
#: ``error_form`` (``"scenario"``: the scenario's reward as written; ``"linear"``/``"log"``: that
#: error term with weight ``w_error``, docs/environment.md), ``action_penalty`` (c: every arm's
#: training reward less c·mean(a²) of its action a ∈ [−1, 1]^m), ``critic_warmup`` (agent-steps
#: during which only the critic learns, the actor held where it started: the QP for a residual),
#: ``residual_space`` (``"joint"``, or ``"null"``: the tool Jacobian's null space, where a residual
#: cannot move the tool; coop_marl.learning.wrappers.ResidualAdapter)
COMMON_KEYS: Mapping[str, type] = MappingProxyType({
    "total_steps": int, "num_envs": int, "workers": int, "n_steps": int, "learning_rate": float, "gamma": float,
    "log_std_init": float, "net_arch": list, "scale": float, "save_every": int,
    "error_form": str, "w_error": float, "action_penalty": float, "critic_warmup": int, "residual_space": str,
})
#: the keys added in hyper-parameter version 4 with the values that reproduce a run from before
#: them (what a checkpoint whose provenance lacks one was trained with)
INERT: Mapping[str, Any] = MappingProxyType({"error_form": "scenario", "w_error": 1.0, "action_penalty": 0.0, "critic_warmup": 0,
                                             "residual_space": "joint"})
#: the values a string hyper-parameter may take
CHOICES: Mapping[str, tuple[str, ...]] = MappingProxyType({"error_form": ("scenario", "linear", "log"),
                                                           "residual_space": ("joint", "null")})
#: the whole-number hyper-parameters that may be 0 (the others are counts >= 1)
ZERO_OK = ("workers", "critic_warmup")


def training_scenario(scenario, params: Mapping[str, Any]):
    """``scenario`` with a run's reward: its own when ``error_form = "scenario"`` (also when
    ``params``, an older run's, lacks the key: :data:`INERT`), else that error form with weight
    ``w_error``."""
    params = {**INERT, **params}
    extra = {}
    if "message_cost" in params:  # a send gate's: each message priced, the team's mean reward (a message helps the others),
        # and the log error term's scale (the error at which it reaches ln 2), where the gate's choices matter
        extra = {"message_cost": float(params["message_cost"]), "mode": "team", "error_scale": float(params["error_scale"])}
    if params["error_form"] == "scenario":
        return scenario.with_overrides(**extra) if extra else scenario
    return scenario.with_overrides(error_form=params["error_form"], w_error=float(params["w_error"]), **extra)  # (a train split takes them for every draw)


@dataclass(frozen=True)
class Algorithm:
    """One learned baseline.

    Args:
        name: the registry name (``coop-marl train --algorithms NAME``, ``policies.make(NAME, env)``,
            the zoo folder ``NAME-<robot>``, the section ``[NAME]`` of ``hyperparams.toml``).
        mode: ``"residual"`` (u = Π(u_base + α·a⊙θ̇_max)), ``"scratch"`` (u = Π(a⊙θ̇_max)) or
            ``"gate"`` (a learned send gate on an event-triggered base's threshold,
            :class:`~coop_marl.learning.wrappers.GateAdapter`).
        base: the hand-written policy a residual acts on (``"qp"``, ``"qp_observer"``,
            ``"qp_aware"``), a gate on (``"qp_event"``); ``"zero"`` from scratch.
        build: ``build(vec_env, params, seed, device)`` → a fresh model to train (its actor an SB3
            ``ActorCriticPolicy`` MLP, or give ``export`` for another layout).
        load: ``load(model_zip, vec_env_or_None, device)`` → the saved model (unpickles: trusted
            files only — a resumed run of one's own, or ``trust=True``).
        keys: its own hyper-parameters and their types, beyond :data:`COMMON_KEYS`.
        export: writes the model's actor as the data-only checkpoint (default: an SB3
            ``ActorCriticPolicy`` MLP, :func:`~coop_marl.learning.checkpoint.export_sb3`).
        critic_state: train on the vector env's observations with the team's state appended
            (``vector_env(..., critic_state=True)``), for a centralised critic; the actor, and the
            checkpoint, read the arm's own observation (its first columns).
        summary: one line for ``--help`` and the docs.
    """

    name: str
    mode: Literal["residual", "scratch", "gate"]
    base: str
    build: Callable[[Any, dict, int, str], Any]
    load: Callable[[Path, Any, str], Any]
    keys: Mapping[str, type] = field(default_factory=dict)
    export: Callable[[Any, Path, dict], Path] = checkpoint.export_sb3
    critic_state: bool = False
    summary: str = ""

    def __post_init__(self) -> None:
        if self.mode not in ("residual", "scratch", "gate"):
            raise CoopMarlError(f"algorithm {self.name!r}: mode {self.mode!r}; expected 'residual', 'scratch' or 'gate'")
        if self.mode == "gate" and self.base != "qp_event":
            raise CoopMarlError(f"algorithm {self.name!r}: a send gate acts on base 'qp_event', not {self.base!r}")
        if self.base not in checkpoint.BASES or (self.mode == "scratch") != (self.base == "zero"):
            raise CoopMarlError(f"algorithm {self.name!r}: base {self.base!r} with mode {self.mode!r}; a residual acts on "
                                f"one of {[b for b in checkpoint.BASES if b != 'zero']}, a policy from scratch on 'zero'")

    @property
    def all_keys(self) -> dict[str, type]:
        """Every hyper-parameter of a run of this algorithm and its type."""
        return {**COMMON_KEYS, **self.keys}


#: every registered algorithm by name, in registration order
ALGORITHMS: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    """Add ``algorithm`` to :data:`ALGORITHMS` (a name registered twice is an error)."""
    if algorithm.name in ALGORITHMS:
        raise CoopMarlError(f"algorithm {algorithm.name!r} is registered twice")
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


def get(name: str) -> Algorithm:
    """The algorithm registered as ``name``; CoopMarlError listing the registered ones."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise CoopMarlError(f"algorithm {name!r}{nearest(name, ALGORITHMS)}; expected one of {list(ALGORITHMS)}") from None
