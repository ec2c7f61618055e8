"""A2C with parameter sharing (stable-baselines3), as a residual on ``qp_observer``: the
synchronous on-policy baseline beside PPO (no clipping, no epochs over a rollout)."""

from __future__ import annotations

from .base import Algorithm, register


def build(vec, p: dict, seed: int, device: str):
    from stable_baselines3 import A2C

    from ..activations import Tanh

    return A2C("MlpPolicy", vec, learning_rate=p["learning_rate"], n_steps=p["n_steps"], gamma=p["gamma"],
               gae_lambda=p["gae_lambda"], ent_coef=p["ent_coef"], seed=seed, device=device, verbose=0,
               policy_kwargs={"log_std_init": p["log_std_init"], "net_arch": list(p["net_arch"]), "activation_fn": Tanh})


def load(path, vec, device: str):
    from stable_baselines3 import A2C

    return A2C.load(path, env=vec, device=device)


register(Algorithm("residual_a2c_observer", "residual", "qp_observer", build, load,
                   {"gae_lambda": float, "ent_coef": float}, summary="A2C's correction on the QP with the reference observer"))
