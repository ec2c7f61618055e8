"""The environments learned policies train on (the ``rl`` extra): the wrapped ParallelEnv, SB3
through SuperSuit, and RLlib's PettingZoo wrapper over the same env.

A learned policy acts through :class:`~coop_marl.learning.wrappers.ResidualAdapter`: a residual
on a QP (``base="qp"`` or ``"qp_observer"``, u = Π(u_base + α·a⊙θ̇_max)) or a policy from scratch
(``base="zero"``, α = 1, u = Π(a⊙θ̇_max)); training and evaluation apply the same projection.
The native SB3 vector env is :mod:`coop_marl.learning.vector`.
"""

from __future__ import annotations

from typing import Any

from ..errors import CoopMarlError
from ..task.scenario import load_scenario
from .vector import make_copy
from .wrappers import black_death

__all__ = ["SHARED_POLICY", "make_parallel", "make_vec_env", "resolve_base", "rllib_env_creator", "shared_policy"]

MODES = {"residual": ("qp", None), "scratch": ("zero", 1.0), "gate": ("qp_event", None)}
#: the QPs a residual policy can learn on (and the event-triggered one a send gate acts on)
RESIDUAL_BASES = ("qp", "qp_observer", "qp_aware")
GATE_BASES = ("qp_event",)


def resolve_base(mode: str, base: str | None) -> tuple[str, float | None]:
    if mode not in MODES:
        raise CoopMarlError(f"mode {mode!r}; expected one of {sorted(MODES)}")
    default, fixed_scale = MODES[mode]
    if base is None or mode == "scratch":
        if mode == "scratch" and base not in (None, "zero"):
            raise CoopMarlError(f"base {base!r} with mode 'scratch': PPO from scratch acts alone (base 'zero')")
        return default, fixed_scale
    if mode == "gate":
        if base not in GATE_BASES:
            raise CoopMarlError(f"send gate base {base!r}; expected one of {list(GATE_BASES)} (an event-triggered rule)")
        return base, fixed_scale
    if base not in RESIDUAL_BASES:
        raise CoopMarlError(f"residual base {base!r}; expected one of {list(RESIDUAL_BASES)}")
    return base, fixed_scale


def make_parallel(scenario: str = "ring4", mode: str = "residual", scale: float = 0.2, base: str | None = None,
                  **overrides: Any):
    """The wrapped ParallelEnv a learned policy trains on (``base``: the residual's QP, default ``"qp"``)."""
    resolve_base(mode, base)  # the checks and messages of the learned modes
    return make_copy(load_scenario(scenario, **overrides), mode, scale, base)


def make_vec_env(scenario: str = "ring4", mode: str = "residual", num_envs: int = 1, num_cpus: int = 0,
                 scale: float = 0.2, base: str | None = None, **overrides: Any):
    """SB3 VecEnv over every agent of ``num_envs`` copies (parameter sharing), via SuperSuit."""
    import supersuit as ss

    env = black_death(make_parallel(scenario, mode, scale, base, **overrides))
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, num_envs, num_cpus=num_cpus, base_class="stable_baselines3")
    inner = vec.venv
    if not hasattr(inner, "seed"):
        # SuperSuit 3.11's SB3 adapter forwards VecEnv.seed() to a concatenated env that only
        # takes reset(seed=...); a seeded reset now makes the following resets deterministic.
        inner.seed = lambda seed=None: (inner.reset(seed=seed), [seed])[1]
    return vec


SHARED_POLICY = "shared"


def shared_policy(agent_id, *args, **kwargs) -> str:
    """RLlib policy mapping: every arm uses the one shared policy (parameter sharing)."""
    return SHARED_POLICY


def rllib_env_creator(config: dict):
    """RLlib env factory: ``ParallelPettingZooEnv`` over the same wrapped env as SB3 training."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    return ParallelPettingZooEnv(make_parallel(config["scenario"], config["mode"], config["scale"], config.get("base")))
