"""Learned policies loaded from a checkpoint, acting through the same residual map and safety
projection as in training: the data-only format (:mod:`coop_marl.learning.checkpoint`), a
trusted SB3 ``model.zip`` of any registered algorithm, an RLlib checkpoint.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from ..errors import CoopMarlError, PolicyError, TransferWarning
from . import checkpoint, envelope
from .envs import resolve_base
from .wrappers import GateAdapter, ResidualAdapter

__all__ = ["LearnedPolicy", "RLlibPolicy", "convert_checkpoint", "load_config", "save_policy"]


def convert_checkpoint(src: str | Path, out: str | Path | None = None, settings: dict | None = None) -> Path:
    """Write the data-only checkpoint of a trusted SB3 run (``model.zip`` + ``config.json``).

    This unpickles ``model.zip``: run it only on files you trust. ``out`` defaults to the
    run's own folder. A bare ``model.zip`` (SB3's own ``model.save``, no ``config.json``) needs
    ``settings``, what it trained with on :func:`coop_marl.vector_env`: ``scenario`` and ``mode``
    (``"residual"`` or ``"scratch"``), and for a residual ``base``, ``scale`` and ``space``."""
    if settings:
        return _convert_bare(Path(src), out, settings)
    model_path, config = load_config(src)
    algorithm = _algorithm_of(config, src)
    model = algorithm.load(model_path, None, "cpu")
    return algorithm.export(model, Path(out) if out is not None else model_path.parent, config)


def save_policy(model, vec, folder: str | Path, algorithm: str | None = None) -> Path:
    """Write the data-only checkpoint of an SB3 PPO model trained on ``vec``, a
    :func:`coop_marl.vector_env` (mode ``"residual"`` or ``"scratch"``): its actor's weights and
    what it acts through and on, from ``vec`` (:meth:`~coop_marl.learning.vector.ArmsVecEnv.policy_config`).
    ``policies.make(NAME, env, path=folder)``, the leaderboard's ``NAME=folder`` and the model
    zoo's format read it, NAME the registered algorithm of its mode and base (``residual_ppo`` on
    ``qp``, ``residual_ppo_observer`` on ``qp_observer``, ``ppo`` from scratch); ``algorithm``
    records another. Returns the folder."""
    from ..version import __version__
    from .envelope import envelope_of
    from .randomise import training_draws

    config = vec.policy_config()
    if config.pop("critic_state"):
        raise PolicyError("save_policy: this vector env appends the team state to every observation (critic_state=True), "
                          "so a plain PPO actor reads it too and cannot act on the env's own observation; train a "
                          "centralised critic with coop-marl train --algorithms residual_mappo_observer")
    if algorithm is None:
        algorithm = _plain_algorithm(config["mode"], config["base"]) or f"{config['mode']}_{config['base']}"
    envelope = envelope_of([d for s in vec.scenarios for d in training_draws(s, vec.copies_count)])
    provenance = {**config, "algorithm": algorithm, "package_version": __version__, "envelope": envelope,
                  "agent_steps": int(model.num_timesteps), "saved_by": "coop_marl.learning.save_policy"}
    return checkpoint.export_sb3(model, folder, provenance)


def _plain_algorithm(mode: str, base: str) -> str | None:
    """The first registered algorithm of ``mode`` on ``base`` whose actor reads the env's own
    observation (no centralised critic's team state), or None."""
    from .algorithms import ALGORITHMS

    return next((a.name for a in ALGORITHMS.values() if a.mode == mode and a.base == base and not a.critic_state), None)


def _convert_bare(src: Path, out: str | Path | None, settings: dict) -> Path:
    """:func:`convert_checkpoint` of a bare SB3 ``model.zip``: its settings rebuild the vector env
    it trained on (one copy), whose record the checkpoint takes (:func:`save_policy`)."""
    from .algorithms import ALGORITHMS
    from .vector import vector_env

    model_path = src / "model.zip" if src.is_dir() else src
    if not model_path.is_file():
        raise CoopMarlError(f"checkpoint {str(src)!r} not found: expected an SB3 model.zip (or a folder with one)")
    if not settings.get("scenario") or settings.get("mode") not in ("residual", "scratch"):
        raise CoopMarlError(f"{str(src)!r}: give the scenario and the mode it trained with (--scenario NAME --mode residual|scratch); "
                            f"got scenario {settings.get('scenario')!r}, mode {settings.get('mode')!r}")
    mode = settings["mode"]
    kw = {k: settings[k] for k in ("base", "scale", "space") if settings.get(k) is not None} if mode == "residual" else {}
    extra = [k for k in ("base", "scale", "space") if settings.get(k) is not None and mode != "residual"]
    if extra:
        raise CoopMarlError(f"{str(src)!r}: {extra} are a residual's settings; mode 'scratch' has none (leave them out)")
    vec = vector_env(settings["scenario"], 1, mode, **kw)
    try:
        name = _plain_algorithm(mode, vec.policy_config()["base"]) or "ppo"
        model = ALGORITHMS[name].load(model_path, None, "cpu")
        return save_policy(model, vec, Path(out) if out is not None else model_path.parent)
    finally:
        vec.close()


def _algorithm_of(config: dict, path):
    """The algorithm record a run's ``config.json`` names (runs before the records: PPO)."""
    from .algorithms import ALGORITHMS

    name = config.get("algorithm") or ("ppo" if config.get("mode") == "scratch" else "residual_ppo")
    if name not in ALGORITHMS:
        raise PolicyError(f"checkpoint {str(path)!r} was trained by {name!r}, which is not a registered algorithm "
                          f"({list(ALGORITHMS)}); install the package version that trained it")
    return ALGORITHMS[name]


def load_config(path: str | Path) -> tuple[Path, dict]:
    """The model file and its config from a checkpoint folder or its ``model.zip``."""
    p = Path(path)
    model = p / "model.zip" if p.is_dir() else p
    cfg = model.parent / "config.json"
    if p.is_dir() and not model.is_file():
        hint = " (it holds policy.json: a data-only checkpoint, read without model.zip)" if (p / "policy.json").is_file() else ""
        raise CoopMarlError(f"checkpoint folder {str(path)!r} has no model.zip{hint}; expected a run folder of "
                            "coop-marl train, or its model.zip")
    if not model.is_file():
        raise CoopMarlError(f"checkpoint {str(path)!r} not found: expected a run folder with model.zip, or the .zip itself")
    if not cfg.is_file():
        raise CoopMarlError(f"checkpoint {str(model)!r} has no config.json beside it (SB3's own save, not coop-marl train's), so "
                            "nothing says what it acts through: save the model with coop_marl.learning.learned.save_policy(model, "
                            f"vec, FOLDER), or convert it: coop-marl checkpoint convert {model} --scenario NAME --mode residual|scratch "
                            "[--base qp|qp_observer --scale ALPHA --space joint|null]")
    return model, json.loads(cfg.read_text(encoding="utf-8"))


def adapter_for(env, mode: str, base: str, scale: float, space: str = "joint", send: bool = False) -> ResidualAdapter:
    """The map a learned policy of ``mode`` acts through: the residual's (with its send entry
    when ``send``), or the send gate's (``mode="gate"``)."""
    if mode == "gate":
        return GateAdapter(env, base=base, reach=scale)
    return ResidualAdapter(env, base=base, scale=scale, space=space, send=send)


class _ResidualPolicy:
    """A network acting through :class:`ResidualAdapter`: u = Π(u_base + α·a⊙θ̇_max)."""

    adapter: ResidualAdapter

    def reset(self, seed=None) -> None:
        self.adapter.reset(seed)

    def _predict(self, batch: np.ndarray) -> np.ndarray:
        """Deterministic actions (k, m) in [−1, 1] for k stacked extended observations."""
        raise NotImplementedError

    def __call__(self, observations):
        ext = self.adapter.augment(observations)
        agents = [a for a in self.env.agents if a in ext]
        if not agents:
            return {}
        base = self.env.unwrapped
        out = {}
        for a, result in zip(agents, self.adapter.commands(agents, self._predict(np.array([ext[a] for a in agents])))):
            out[a] = result.u
            base.annotate(a, result.info())
        return out


UNTRUSTED = (
    "{what} {path!r} is a pickle: loading it runs whatever code its author put in it. Evaluate the "
    "data-only format instead (convert a checkpoint you trust: coop-marl checkpoint convert {path}), or "
    "pass trust=True (--trust-checkpoint on the command line) if you trust the file"
)


class LearnedPolicy(_ResidualPolicy):
    """A learned PPO actor acting through the same residual map and projection as in training.

    ``path``: a run folder with ``policy.json`` and ``policy.safetensors`` (data only, see
    :mod:`coop_marl.learning.checkpoint`). An SB3 ``model.zip`` is unpickled only with
    ``trust=True``.
    """

    def __init__(self, env, path: str | Path, expect_mode: str | None = None, trust: bool = False,
                 expect_base: str | None = None):
        self.env = env
        self.name = "learned"
        self._expect_base = expect_base
        kind, where = checkpoint.find(path)
        if kind == "rllib":
            raise PolicyError(f"checkpoint {str(path)!r} is an RLlib run; evaluate it as rllib={path} (with trust)")
        if kind == "sb3":
            if not trust:
                raise PolicyError(UNTRUSTED.format(what="SB3 checkpoint", path=str(path)))
            self._init_trusted_sb3(path, expect_mode)
            return
        ckpt = checkpoint.read(where)
        self.config = ckpt.meta
        self._check_kind(path, ckpt.meta["mode"], ckpt.meta["base"], expect_mode)
        #: the scenarios the policy was trained on (from its provenance)
        self.trained_on = tuple(ckpt.meta["provenance"].get("trained_on") or [ckpt.meta["provenance"].get("scenario", "?")])
        base, fixed = resolve_base(ckpt.meta["mode"], ckpt.meta["base"])
        raw = env.unwrapped
        trained_on = ckpt.meta.get("provenance", {}).get("scenario")
        if ckpt.meta["robot"] != raw.robot.name:
            raise PolicyError(f"checkpoint {str(path)!r} was trained on the {ckpt.meta['robot']} (scenario {trained_on!r}); "
                              f"this env ({raw.scenario.id}) has the {raw.robot.name}: evaluate it on a scenario of the "
                              f"{ckpt.meta['robot']} or train one for this robot (coop-marl train)")
        graph = ckpt.is_graph  # its weights do not depend on the slot count: any neighbour slots
        if not graph and ckpt.meta["neighbor_slots"] != raw.num_slots:
            raise PolicyError(f"checkpoint {str(path)!r} observes {ckpt.meta['neighbor_slots']} neighbour slots; this env "
                              f"({raw.scenario.id}) has {raw.num_slots}: make it with neighbor_slots={ckpt.meta['neighbor_slots']} "
                              "(possible when its graph's largest degree is not more)")
        self.adapter = adapter_for(env, ckpt.meta["mode"], base, fixed or ckpt.meta["scale"], ckpt.meta.get("residual_space", "joint"),
                                   ckpt.meta.get("send", False))
        if graph:  # the same fields per arm and per neighbour slot, the action's width (checked as it is rebuilt)
            self._check_spaces(path, self.adapter.observation_space.shape, (ckpt.action_dim,))
            self._actor = ckpt.actor(self.adapter.obs_layout)
        else:
            self._check_spaces(path, (ckpt.observation_dim,), (ckpt.action_dim,))
            self._actor = ckpt.actor()
        #: where this env lies outside the policy's training envelope (empty: inside)
        self.transfer = envelope.gaps(envelope.recorded_envelope(ckpt.meta), raw.scenario)
        if self.transfer:
            warnings.warn(TransferWarning(
                f"checkpoint {str(path)!r} (trained on {', '.join(self.trained_on)}) acts on {raw.scenario.id} outside its "
                f"training envelope: {'; '.join(self.transfer)}; its numbers here measure transfer (docs/learning.md)"), stacklevel=4)

    def _init_trusted_sb3(self, path, expect_mode) -> None:
        model_path, self.config = load_config(path)
        self._check_kind(path, self.config.get("mode"), self.config.get("base") or "qp", expect_mode)
        self.trained_on = tuple(self.config.get("trained_on") or [self.config.get("scenario", "?")])
        base, fixed = resolve_base(self.config["mode"], self.config.get("base"))
        self.adapter = adapter_for(self.env, self.config["mode"], base, fixed or self.config["scale"],
                                   self.config.get("hyperparams", {}).get("residual_space", "joint"), self.config.get("send", False))
        model = _algorithm_of(self.config, path).load(model_path, None, "cpu")
        self._check_spaces(path, model.observation_space.shape, model.action_space.shape)
        self._actor = lambda batch: model.predict(batch, deterministic=True)[0]

    def _check_kind(self, path, mode, base, expect_mode) -> None:
        wrong_mode = expect_mode is not None and mode != expect_mode
        wrong_base = self._expect_base is not None and mode == "residual" and base != self._expect_base
        if not (wrong_mode or wrong_base):
            return
        from .algorithms import ALGORITHMS

        # the policy to evaluate it as: the run's recorded algorithm, else those of its mode (and base)
        recorded = self.config.get("algorithm") or self.config.get("provenance", {}).get("algorithm")
        right = recorded if recorded in ALGORITHMS else " or ".join(
            a.name for a in ALGORITHMS.values() if a.mode == mode and (mode != "residual" or a.base == base)) or "?"
        if wrong_mode:
            raise PolicyError(f"checkpoint {str(path)!r} is a {mode!r} run; expected {expect_mode!r}: evaluate it as {right}={path}")
        raise PolicyError(f"checkpoint {str(path)!r} is a residual on {base!r}, not on {self._expect_base!r}; "
                          f"evaluate it as {right}={path}")

    def _check_spaces(self, path, obs_shape, act_shape) -> None:
        have, have_act = self.adapter.observation_space.shape, self.adapter.action_space.shape
        if tuple(obs_shape) != have or tuple(act_shape) != have_act:
            raise PolicyError(
                f"checkpoint {str(path)!r} was trained on {self.config.get('scenario') or self.config.get('provenance', {}).get('scenario')!r} "
                f"with observations {tuple(obs_shape)} and actions {tuple(act_shape)}; this env ({self.env.unwrapped.scenario.id}) "
                f"has {have} and {have_act}. Train on this scenario or evaluate on the checkpoint's"
            )

    def _predict(self, batch: np.ndarray) -> np.ndarray:
        return self._actor(batch)


class RLlibPolicy(_ResidualPolicy):
    """An RLlib PPO checkpoint (``baselines/rllib_ppo.py``) acting through the same residual map
    and projection as in training; inference runs here, without a Ray runtime."""

    def __init__(self, env, path: str | Path, trust: bool = False):
        if not trust:
            raise PolicyError(UNTRUSTED.format(what="RLlib checkpoint", path=str(path)).replace(
                "convert a checkpoint you trust: coop-marl checkpoint convert", "RLlib modules have no converter yet:"))
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        run = Path(path)
        cfg_file = run / "coop_marl.json"
        if not cfg_file.is_file():
            raise CoopMarlError(f"RLlib checkpoint {str(path)!r} not found: expected a folder with coop_marl.json")
        self.env, self.name, self._torch = env, "rllib", torch
        self.config = json.loads(cfg_file.read_text(encoding="utf-8"))
        base, fixed = resolve_base(self.config["mode"], self.config.get("base"))
        self.adapter = ResidualAdapter(env, base=base, scale=fixed or self.config["scale"])
        module_dir = run / "learner_group" / "learner" / "rl_module" / self.config["policy_id"]
        self.module = RLModule.from_checkpoint(module_dir)
        want = self.module.observation_space.shape
        if want != self.adapter.observation_space.shape:
            raise PolicyError(
                f"RLlib checkpoint {str(path)!r} was trained on observations {want}; this env has "
                f"{self.adapter.observation_space.shape}"
            )

    def _predict(self, batch: np.ndarray) -> np.ndarray:
        from ray.rllib.core.columns import Columns

        with self._torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: self._torch.as_tensor(batch)})
        logits = out[Columns.ACTION_DIST_INPUTS].numpy()
        return logits[:, : logits.shape[1] // 2]  # diagonal Gaussian (mean, log std): act on the mean
