"""The policy registry: ``make(name, env)`` for the hand-written policies of
:mod:`coop_marl.control.policy` and the learned ones of :mod:`coop_marl.learning`.

A policy is bound to one env: ``policy(observations) -> actions`` (dicts keyed by agent).
The learned ones (``residual_ppo`` on ``qp``, ``residual_ppo_observer`` on ``qp_observer``,
``ppo``) load the bundled model zoo's checkpoint for the env's robot, or ``path=`` one's own.

    policy = coop_marl.policies.make("qp", env)
    obs, _ = env.reset(seed=0)
    obs, rewards, term, trunc, infos = env.step(policy(obs))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .control.policy import BASE_POLICIES, Policy, QPPolicy, RandomPolicy, ZeroPolicy, build
from .errors import PolicyError

__all__ = ["POLICIES", "Policy", "PolicyError", "QPPolicy", "RandomPolicy", "ZeroPolicy", "make", "register"]


POLICIES: dict[str, Callable[..., Policy]] = {}


def register(name: str, factory: Callable[..., Policy]) -> None:
    """Make ``make(name, env, **kw)`` call ``factory(env, **kw)``."""
    POLICIES[name] = factory


for _name, _factory in BASE_POLICIES.items():
    register(_name, _factory)


def _learned(algorithm: str):
    def factory(env, path=None, **kw):
        from .learning.train import ALGORITHMS
        from .learning.training import LearnedPolicy

        if path is None:
            from .learning import zoo

            path = zoo.find(algorithm, env.unwrapped.robot.name)
        mode, base = ALGORITHMS[algorithm]
        return LearnedPolicy(env, path, expect_mode=mode, expect_base=base, **kw)

    return factory


def _rllib(env, path=None, **kw):
    if path is None:
        raise PolicyError("an RLlib policy needs its checkpoint folder: make('rllib', env, path='runs/rllib_…', trust=True) "
                          "in Python, rllib=PATH with --trust-checkpoint on the command line")
    from .learning.training import RLlibPolicy

    return RLlibPolicy(env, path, **kw)


register("rllib", _rllib)
for _name in ("residual_ppo", "residual_ppo_observer", "ppo"):
    register(_name, _learned(_name))
#: the registered policies that load a checkpoint (``name=PATH`` on the command line; without a
#: path, the first three load the model zoo's for the env's robot)
LEARNED = ("residual_ppo", "residual_ppo_observer", "ppo", "rllib")


def make(name: str, env, **kwargs: Any) -> Policy:
    """The policy registered as ``name``, bound to ``env``."""
    return build(POLICIES, name, env, **kwargs)
