"""The graph policy (:mod:`coop_marl.learning.graph`) as a residual on ``qp_observer``: PPO with
parameter sharing, and MAPPO (a centralised critic). The actor and the critic each have their
own graph encoder; the checkpoint holds the actor's, rebuilt for any env's neighbour slots."""

from __future__ import annotations

from .base import Algorithm, register
from .ppo import KEYS


def _policy_kwargs(vec, p: dict) -> dict:
    from ..activations import Tanh
    from ..graph import GraphExtractor, actor_layout

    return {"log_std_init": p["log_std_init"], "net_arch": list(p["net_arch"]), "activation_fn": Tanh,
            "optimizer_kwargs": {"foreach": True}, "share_features_extractor": False,
            "features_extractor_class": GraphExtractor,
            "features_extractor_kwargs": {"layout": actor_layout(vec), "encoder": list(p["encoder"]), "activation": "tanh"}}


def _ppo(policy, vec, p: dict, seed: int, device: str, **extra):
    from stable_baselines3 import PPO

    return PPO(policy, vec, learning_rate=p["learning_rate"], n_steps=p["n_steps"], batch_size=p["batch_size"],
               n_epochs=p["n_epochs"], gamma=p["gamma"], gae_lambda=p["gae_lambda"], seed=seed, device=device, verbose=0,
               policy_kwargs={**_policy_kwargs(vec, p), **extra})


def build(vec, p: dict, seed: int, device: str):
    return _ppo("MlpPolicy", vec, p, seed, device)


def build_mappo(vec, p: dict, seed: int, device: str):
    from ..graph import structure
    from .mappo import central_critic_policy

    # the actor's heads read the graph encoding of the arm's own observation (the extractor's first
    # columns); the critic's, its own encoding and the team state after it
    st = structure(_policy_kwargs(vec, p)["features_extractor_kwargs"]["layout"])
    return _ppo(central_critic_policy(), vec, p, seed, device, actor_dim=st.own_width + 2 * int(p["encoder"][-1]))


def load(path, vec, device: str):
    from stable_baselines3 import PPO

    return PPO.load(path, env=vec, device=device)


def load_mappo(path, vec, device: str):
    from .mappo import central_critic_policy

    central_critic_policy()
    return load(path, vec, device)


GRAPH_KEYS = {**KEYS, "encoder": list}

register(Algorithm("residual_ppo_graph", "residual", "qp_observer", build, load, GRAPH_KEYS,
                   summary="PPO's correction on the QP with the reference observer, a graph policy over the neighbours"))
register(Algorithm("residual_mappo_graph", "residual", "qp_observer", build_mappo, load_mappo, GRAPH_KEYS, critic_state=True,
                   summary="MAPPO's correction on the QP with the reference observer, a graph policy (a centralised critic)"))
