"""PPO with parameter sharing (stable-baselines3): residual on ``qp``, residual on ``qp_observer``,
and from scratch."""

from __future__ import annotations

from .base import Algorithm, register


def build(vec, p: dict, seed: int, device: str):
    from stable_baselines3 import PPO

    from ..activations import Tanh

    # Adam's update in torch's foreach form: the same numbers (checked bit for bit), less learning time;
    # tanh by numpy's kernel (coop_marl.learning.activations: within an ulp of torch's, less learning time)
    return PPO("MlpPolicy", vec, learning_rate=p["learning_rate"], n_steps=p["n_steps"], batch_size=p["batch_size"],
               n_epochs=p["n_epochs"], gamma=p["gamma"], gae_lambda=p["gae_lambda"], seed=seed, device=device, verbose=0,
               policy_kwargs={"log_std_init": p["log_std_init"], "net_arch": list(p["net_arch"]), "activation_fn": Tanh,
                              "optimizer_kwargs": {"foreach": True}})


def load(path, vec, device: str):
    from stable_baselines3 import PPO

    return PPO.load(path, env=vec, device=device)


KEYS = {"batch_size": int, "n_epochs": int, "gae_lambda": float}

register(Algorithm("residual_ppo", "residual", "qp", build, load, KEYS, summary="PPO's correction on the patent's QP"))
register(Algorithm("residual_ppo_observer", "residual", "qp_observer", build, load, KEYS,
                   summary="PPO's correction on the QP with the reference observer"))
register(Algorithm("ppo", "scratch", "zero", build, load, KEYS, summary="PPO alone, through the safety projection"))
