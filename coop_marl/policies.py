"""The policy registry: ``make(name, env)`` for the hand-written policies of
:mod:`coop_marl.control.policy` and the learned ones of :mod:`coop_marl.learning`.

A policy is bound to one env: ``policy(observations) -> actions`` (dicts keyed by agent).
The learned ones (one per algorithm of :mod:`coop_marl.learning.algorithms`: ``residual_ppo``
on ``qp``, ``residual_ppo_observer`` on ``qp_observer``, ``ppo``, …) load the bundled model zoo's checkpoint for the env's robot, or ``path=`` one's own.

    policy = coop_marl.policies.make("qp", env)
    obs, _ = env.reset(seed=0)
    obs, rewards, term, trunc, infos = env.step(policy(obs))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .control.policy import BASE_POLICIES, PRIVILEGED, Policy, QPPolicy, RandomPolicy, ZeroPolicy, build
from .errors import PolicyError
from .learning.algorithms import ALGORITHMS, Algorithm

__all__ = ["POLICIES", "Policy", "PolicyError", "QPPolicy", "RandomPolicy", "ZeroPolicy", "is_learned", "is_privileged", "make", "names",
           "register"]

#: the hand-written policies and the ones registered by hand; every algorithm of
#: :mod:`coop_marl.learning.algorithms` is a policy too, looked up there when made
POLICIES: dict[str, Callable[..., Policy]] = {}


def register(name: str, factory: Callable[..., Policy]) -> None:
    """Make ``make(name, env, **kw)`` call ``factory(env, **kw)``. A keyword ``factory`` has no
    parameter for is refused first with a :class:`PolicyError` naming the ones it has (a factory
    taking ``**kw`` checks its own)."""
    POLICIES[name] = factory


for _name, _factory in BASE_POLICIES.items():
    register(_name, _factory)


def _learned(algorithm: Algorithm):
    def factory(env, path=None, trust=False):
        from .learning.learned import LearnedPolicy

        if path is None:
            from .learning import zoo

            path = zoo.find(algorithm.name, env.unwrapped.robot.name)
        return LearnedPolicy(env, path, expect_mode=algorithm.mode, expect_base=algorithm.base, trust=trust)

    return factory


def _rllib(env, path=None, trust=False):
    if path is None:
        raise PolicyError("an RLlib policy needs its checkpoint folder: make('rllib', env, path='runs/rllib_…', trust=True) "
                          "in Python, rllib=PATH with --trust-checkpoint on the command line")
    from .learning.learned import RLlibPolicy

    return RLlibPolicy(env, path, trust=trust)


register("rllib", _rllib)


def _registry() -> dict[str, Callable[..., Policy]]:
    return {**POLICIES, **{name: _learned(a) for name, a in ALGORITHMS.items() if name not in POLICIES}}


def names() -> list[str]:
    """Every policy ``make`` knows: the registered ones and every algorithm's."""
    return sorted(_registry())


def is_learned(name: str) -> bool:
    """Whether ``name`` loads a checkpoint (``name=PATH`` on the command line; without a path, an
    algorithm's policy loads the model zoo's for the env's robot)."""
    return name in ALGORITHMS or name == "rllib"


def is_privileged(name: str) -> bool:
    """Whether ``name`` (a registry name, or a board's row ``name:label``) is a privileged row:
    the ceiling of the scale (``qp_privileged``: what no arm can know), which the board marks and
    leaves out of its ranks and of P(improvement)."""
    return name.split(":")[0].split("=")[0] in PRIVILEGED


def make(name: str, env, **kwargs: Any) -> Policy:
    """The policy registered as ``name`` (or the algorithm of that name's), bound to ``env``."""
    return build(_registry(), name, env, **kwargs)
