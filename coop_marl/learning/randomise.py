"""Domain randomisation over a family's train split (``docs/learning.md``, "Training on a family").

    coop-marl train --scenarios channel:train          # one run group per robot the family draws
    coop-marl train --scenarios channel:train@panda    # the Panda's only
    vec = coop_marl.vector_env("channel:train@iiwa", num_envs=8, mode="residual")

A :class:`TrainSplit` stands in a vector env's scenario list for copies whose scenario is drawn
anew from the family's train split at every reset, with the robot held (a vector env has one
robot). A copy's arm count is held too: SB3's ``VecEnv`` has a fixed number of sub-envs, one per
arm, so copy c keeps the arm count of its first draw, which follows the family's law; everything
else (graph, layout, reference, obstacles, channel, events, dynamics) varies from reset to reset.
Copy c's k-th draw is the train seed ``train_from + c·STRIDE + k`` of the family conditioned on
the robot and that arm count (:func:`coop_marl.task.scenario.draw_held`): the same sequence in
every training run, whose seed varies the reset's initial joint angles and the channel's draws.
A new draw builds a new PyBullet world for the copy (measured: 0.3–0.5 s for 4–8 iiwa, about as
long as stepping one 750-step episode of them).
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pettingzoo.utils.env import ParallelEnv

from ..errors import CoopMarlError
from ..task.family import load_family
from ..task.scenario import Scenario, draw_held, robots_of

__all__ = ["STRIDE", "Redraw", "TrainSplit", "expand_split", "is_split", "parse_split", "training_draws"]

#: train seeds between two copies' sequences (a copy's 100,000 episodes never reach the next one's)
STRIDE = 100_000


@dataclass(frozen=True)
class TrainSplit:
    """A family's train split for one robot, as a vector env's scenario (module docstring).
    ``overrides``: scenario keys every draw takes (a run's reward: ``error_form``, ``w_error``)."""

    family: str
    robot: str
    overrides: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        return f"{self.family}:train@{self.robot}"

    def seed(self, copy: int, episode: int) -> int:
        """The train seed of copy ``copy``'s ``episode``-th draw."""
        return load_family(self.family).train_from + copy * STRIDE + episode

    def draw(self, copy: int, episode: int = 0, num_arms: int | None = None) -> Scenario:
        """Copy ``copy``'s ``episode``-th scenario: the robot held, and its arm count when given
        (the first draw gives the copy's)."""
        held = {"robot": self.robot, **({} if num_arms is None else {"num_arms": num_arms})}
        scenario = draw_held(self.family, self.seed(copy, episode), **held)
        return scenario.with_overrides(**dict(self.overrides)) if self.overrides else scenario

    def sample(self, count: int = 24) -> list[Scenario]:
        """The first draws of ``count`` copies: what the split's envelope and checks read."""
        return [self.draw(c) for c in range(count)]

    def digest(self) -> str:
        """What makes the split's episodes: the family file, the robot and the overrides."""
        fam = load_family(self.family)
        text = Path(fam.source).read_bytes() + repr((self.robot, self.overrides)).encode()
        return hashlib.sha256(text).hexdigest()[:16]

    def with_overrides(self, **overrides: Any) -> TrainSplit:
        return TrainSplit(self.family, self.robot, tuple(sorted({**dict(self.overrides), **overrides}.items())))


def training_draws(s: Scenario | TrainSplit, copies: int) -> list[Scenario]:
    """What a run trains on of ``s``: the scenario, or a train split's first three draws of each
    of its ``copies`` (its envelope is theirs)."""
    return [s] if isinstance(s, Scenario) else [s.draw(c, e, s.draw(c).num_arms if e else None) for c in range(copies) for e in range(3)]


def is_split(item: Any) -> bool:
    """Whether ``item`` names a family's train split (``channel:train``, ``channel:train@iiwa``) or is one."""
    if isinstance(item, TrainSplit):
        return True
    head, colon, tail = str(item).rpartition(":")
    return bool(colon and head and (tail == "train" or tail.startswith("train@")) and not Path(str(item)).is_file())


def parse_split(item: str | TrainSplit) -> TrainSplit:
    """``channel:train@iiwa`` → its :class:`TrainSplit` (validated: the family exists and draws that robot)."""
    if isinstance(item, TrainSplit):
        return item
    from ..task.scenario import parse_name

    spec = parse_name(str(item))  # the family and the robot checked, as at every door
    if spec.kind != "train":
        raise CoopMarlError(f"{str(item)!r} is no family's train split; expected FAMILY:train or FAMILY:train@ROBOT "
                            f"(channel:train@iiwa)")
    head, robot = spec.family, spec.robot
    robots = robots_of(head)
    if not robot:
        if len(robots) > 1:
            raise CoopMarlError(f"{item!r}: family {head!r} draws {robots}; a vector env has one robot: name it, as "
                                f"{head}:train@{robots[0]} (coop-marl train --scenarios {head}:train trains one run per robot)")
        robot = robots[0]
    if robot not in robots:
        raise CoopMarlError(f"{item!r}: family {head!r} draws {robots}, not {robot!r}")
    return TrainSplit(head, robot)


def expand_split(item: str) -> list[TrainSplit]:
    """``channel:train`` → one :class:`TrainSplit` per robot the family draws; ``channel:train@panda`` → that one."""
    head, _, tail = str(item).rpartition(":")
    if "@" in tail:
        return [parse_split(item)]
    return [TrainSplit(head, r) for r in robots_of(head)]


@functools.cache
def max_obstacles(family: str) -> int:
    """The most obstacles a draw of ``family`` can have: its base's and its generator's largest ``count``."""
    from ..task.scenario import load_scenario

    fam = load_family(family)
    count = (fam.obstacles or {}).get("count", 1 if fam.obstacles is not None else 0)
    if isinstance(count, dict):
        count = count["int"][1] if "int" in count else max(count.get("choice", [0]))
    return len(load_scenario(fam.base).obstacles) + int(count)


class Redraw(ParallelEnv):
    """A family's train split as one PettingZoo ParallelEnv: a new draw at every reset, as a
    vector env's copy has (module docstring). The robot is the split's; the arm count is the
    first draw's, held after it, so that the agents and spaces stay fixed (TorchRL and BenchMARL
    fix them at construction). Draw k is the train seed ``train_from + copy·STRIDE + k``.
    ``make(scenario)``: the env of one draw (:func:`coop_marl.learning.vector.make_copy`).
    ``state()`` pads the obstacle centres with zeros to the most obstacles the family draws, so
    that the critic's input keeps one width."""

    metadata = {"name": "coop_marl_train_split"}

    def __init__(self, split: TrainSplit, make, copy: int = 0):
        import gymnasium
        import numpy as np

        self.split, self._make, self.copy = split, make, int(copy)
        first = split.draw(self.copy)
        self.num_arms, self.episode, self._fresh = first.num_arms, 0, True
        self.env = make(first)
        width = self.env.unwrapped.state_space.shape[0] + 3 * (max_obstacles(split.family) - len(first.obstacles))
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (width,), dtype=np.float32)

    def __getattr__(self, name: str):
        if name.startswith("_") or name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def unwrapped(self):
        return self.env.unwrapped

    @property
    def scenario(self) -> Scenario:
        """The draw the env runs now."""
        return self.env.unwrapped.scenario

    def reset(self, seed=None, options=None):
        if not self._fresh:  # the next draw, in a world of its own (a kinematic one of the same arms is moved)
            from ..system import reusing

            self.episode += 1
            old = self.env
            with reusing(old.unwrapped.system.detach_world()):
                self.env = self._make(self.split.draw(self.copy, self.episode, self.num_arms))
            old.close()
        self._fresh = False
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        return self.env.step(actions)

    def state(self):
        import numpy as np

        out = np.zeros(self.state_space.shape, dtype=np.float32)
        got = self.env.state()
        out[: len(got)] = got
        return out

    def observation_space(self, agent):
        return self.env.observation_space(agent)

    def action_space(self, agent):
        return self.env.action_space(agent)

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()
