"""MAPPO (Yu et al., NeurIPS 2022 Datasets and Benchmarks): PPO with parameter sharing and a
centralised critic, as a residual on ``qp_observer``.

The actor sees what every arm sees, its own observation; the critic, which only training uses,
also sees the team: the mean and the maximum over the copy's live arms of every observation
feature (:func:`coop_marl.learning.vector.vector_env` with ``critic_state=True``), a state of
fixed width for any number of arms. The checkpoint holds the actor alone, so the policy acts on
local observations as every other learned policy does.
"""

from __future__ import annotations

from .base import Algorithm, register
from .ppo import KEYS


def _policy_class():
    from stable_baselines3.common.policies import ActorCriticPolicy
    from torch import nn

    class SplitExtractor(nn.Module):
        """The actor's MLP on the first ``actor_dim`` features, the critic's on all of them."""

        def __init__(self, actor_dim: int, full_dim: int, net_arch: list[int], activation_fn):
            super().__init__()

            def mlp(width: int) -> nn.Sequential:
                layers = []
                for h in net_arch:
                    layers += [nn.Linear(width, h), activation_fn()]
                    width = h
                return nn.Sequential(*layers)

            self.actor_dim = actor_dim
            self.policy_net, self.value_net = mlp(actor_dim), mlp(full_dim)
            self.latent_dim_pi = self.latent_dim_vf = net_arch[-1]

        def forward(self, features):
            return self.forward_actor(features), self.forward_critic(features)

        def forward_actor(self, features):
            return self.policy_net(features[..., : self.actor_dim])

        def forward_critic(self, features):
            return self.value_net(features)

    class CentralCriticPolicy(ActorCriticPolicy):
        """SB3's actor-critic MLP whose actor reads the arm's own observation only."""

        def __init__(self, *args, actor_dim: int, **kwargs):
            self.actor_dim = int(actor_dim)
            super().__init__(*args, **kwargs)

        def _build_mlp_extractor(self) -> None:
            arch = self.net_arch if isinstance(self.net_arch, list) else self.net_arch["pi"]
            self.mlp_extractor = SplitExtractor(self.actor_dim, self.features_dim, list(arch), self.activation_fn)

        def _get_constructor_parameters(self) -> dict:
            return {**super()._get_constructor_parameters(), "actor_dim": self.actor_dim}

    return CentralCriticPolicy


_CLASS = None


def central_critic_policy():
    """The SB3 policy class of MAPPO (made once, when SB3 is there)."""
    global _CLASS
    if _CLASS is None:
        _CLASS = _policy_class()
        _CLASS.__module__, _CLASS.__qualname__ = __name__, "CentralCriticPolicy"
    return _CLASS


def __getattr__(name: str):
    if name == "CentralCriticPolicy":  # what a saved model.zip names, for unpickling
        return central_critic_policy()
    raise AttributeError(name)


def build(vec, p: dict, seed: int, device: str):
    from stable_baselines3 import PPO

    from ..activations import Tanh

    return PPO(central_critic_policy(), vec, learning_rate=p["learning_rate"], n_steps=p["n_steps"], batch_size=p["batch_size"],
               n_epochs=p["n_epochs"], gamma=p["gamma"], gae_lambda=p["gae_lambda"], seed=seed, device=device, verbose=0,
               policy_kwargs={"log_std_init": p["log_std_init"], "net_arch": list(p["net_arch"]), "actor_dim": vec.actor_dim,
                              "activation_fn": Tanh, "optimizer_kwargs": {"foreach": True}})


def load(path, vec, device: str):
    from stable_baselines3 import PPO

    central_critic_policy()
    return PPO.load(path, env=vec, device=device)


register(Algorithm("residual_mappo_observer", "residual", "qp_observer", build, load, KEYS, critic_state=True,
                   summary="MAPPO's correction on the QP with the reference observer (a centralised critic)"))
register(Algorithm("gate_mappo", "gate", "qp_event", build, load, {**KEYS, "message_cost": float, "error_scale": float}, critic_state=True,
                   summary="MAPPO's send gate on qp_event's threshold, each message priced (a centralised critic)"))
