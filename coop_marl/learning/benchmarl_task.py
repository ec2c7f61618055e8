"""coop_marl scenarios as BenchMARL tasks (the ``benchmarl`` extra: BenchMARL 1.5.2, TorchRL 0.11.1).

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from coop_marl.learning.benchmarl_task import task

    experiment = Experiment(task=task("ring4"), algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                            seed=0, config=ExperimentConfig.get_from_yaml())
    experiment.run()

Each env is TorchRL's ``PettingZooWrapper`` over :class:`~coop_marl.learning.wrappers.AllArms`
of the scenario (TorchRL fixes its agents and info keys at reset, so arms that join later need
AllArms; ``info["active"]`` says which arms are in the system). One group, ``"arm"``, shares the
policy; actions are joint velocities [rad/s] in the env's box; the state (``env.state()``) is
the critic's input when ``return_state`` is left on. An episode ends when every arm is done
(``done_on_any=False``: an arm that leaves is done, the others go on); :meth:`CoopArmsClass.log_info`
logs the arms' metrics over the arms in the system only. ``mode="residual"`` (or ``"scratch"``,
``"safety"``) trains through the package's wrappers and their safety projection instead;
``send=True`` gives every action the send decision (learning when to talk), and ``mode="gate"``
the learned gate on ``qp_event``'s threshold (one entry per arm).
"""

from __future__ import annotations

import copy
import itertools
from typing import Any

from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from ..task.scenario import list_scenarios, load_scenario
from .randomise import Redraw, is_split, parse_split
from .vector import DEFAULT_SCALE, make_copy
from .wrappers import AllArms

__all__ = ["CoopArmsClass", "CoopArmsTask", "make_env", "task"]


def make_env(config: dict[str, Any], seed: int | None = None, device="cpu") -> PettingZooWrapper:
    """The TorchRL env of a task config: ``scenario``, optional ``mode`` (default ``"raw"``; or
    ``"gate"``, the send gate on ``qp_event``), ``scale``, ``base``, ``send`` (every action's last
    entry decides sending, > 0 sends; ``docs/network.md``), ``return_state`` and any scenario
    override. ``scenario`` may be a family's train split (``"channel:train@iiwa"``): a new draw
    every reset, with the robot and the first draw's arm count held
    (:class:`~coop_marl.learning.randomise.Redraw`); ``copy`` picks the sequence of draws (the
    train seeds ``train_from + copy·STRIDE + k``; the task gives each of its envs its own)."""
    config = dict(config)
    scenario = config.pop("scenario")
    mode = config.pop("mode", "raw")
    scale, base = config.pop("scale", DEFAULT_SCALE.get(mode, 0.2)), config.pop("base", None)
    send, return_state = bool(config.pop("send", False)), config.pop("return_state", True)
    copy = config.pop("copy", 0)
    if is_split(scenario):  # a family's train split: a new draw every reset
        split = parse_split(scenario)
        split = split.with_overrides(**config) if config else split
        env = AllArms(Redraw(split, lambda s: make_copy(s, mode, scale, base, send=send), copy))
    else:
        env = AllArms(make_copy(load_scenario(scenario, **config), mode, scale, base, send=send))
    return PettingZooWrapper(env=env, use_mask=False, categorical_actions=False, return_state=return_state,
                             seed=seed, device=device, done_on_any=False)


class CoopArmsClass(TaskClass):
    """A coop_marl scenario as a BenchMARL task; its config as for :func:`make_env`."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device):
        config = copy.deepcopy(self.config)
        made = itertools.count()  # a train split: each env made draws its own sequence

        return lambda: make_env({**config, "copy": next(made)} if is_split(config["scenario"]) else config, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        if "max_cycles" in self.config:
            return int(self.config["max_cycles"])
        scenario = self.config["scenario"]
        return int((parse_split(scenario).draw(0) if is_split(scenario) else load_scenario(scenario)).max_cycles)

    def group_map(self, env) -> dict[str, list[str]]:
        return env.group_map

    def state_spec(self, env):
        return Composite({"state": env.observation_spec["state"].clone()}) if "state" in env.observation_spec.keys() else None

    def action_mask_spec(self, env):
        return None

    def observation_spec(self, env) -> Composite:
        return self._only(env, "observation")

    def info_spec(self, env):
        return self._only(env, "info")

    @staticmethod
    def _only(env, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in env.group_map:
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def action_spec(self, env) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "coop_marl"

    @staticmethod
    def log_info(batch) -> dict[str, float]:
        """The arms' metrics over the arms in the system only (``info["active"]`` = 1):
        ``collection/arm/live/<key>`` for the tracking error [m], μ, violations and cost (means)
        and the nearest distance [m] (minimum). BenchMARL's own ``collection/arm/info/*`` means
        take every arm, so they read NaN while one is outside the system."""
        import torch

        info = batch.get(("next", "arm", "info"))
        live = info.get("active") > 0.5
        out = {"collection/arm/live/share": live.to(torch.float).mean().item()}
        if not live.any():
            return out
        for key in ("tracking_error", "manipulability", "cost", "joint_limit_violation", "velocity_limit_violation"):
            if key in info.keys():
                out[f"collection/arm/live/{key}"] = info.get(key)[live].to(torch.float).mean().item()
        if "min_obstacle_distance" in info.keys():
            out["collection/arm/live/min_obstacle_distance"] = info.get("min_obstacle_distance")[live].to(torch.float).min().item()
        return out


def task(scenario: str = "ring4", **config: Any) -> CoopArmsClass:
    """The BenchMARL task of ``scenario`` (a bundled name, a TOML path, a family's draw, or its
    train split for one robot, ``"channel:train@iiwa"``: a new draw every reset); ``config`` as for
    :func:`make_env` (``mode``, ``scale``, ``base``, ``return_state``, scenario overrides)."""
    name = parse_split(scenario).name.replace(":", "_").replace("@", "_") if is_split(scenario) else load_scenario(scenario).name
    return CoopArmsClass(name=name.upper(), config={"scenario": scenario, **config})


# BenchMARL's task enum: one member per bundled scenario (CoopArmsTask.RING4.get_task(config)).
CoopArmsTask = Task("CoopArmsTask", {name.upper(): None for name in list_scenarios()})
CoopArmsTask.associated_class = staticmethod(lambda: CoopArmsClass)
