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

from ..errors import CoopMarlError
from ..task.family import load_family
from ..task.scenario import Scenario, draw_held

__all__ = ["STRIDE", "TrainSplit", "expand_split", "is_split", "parse_split", "training_draws"]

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
    head, _, tail = str(item).rpartition(":")
    robot = tail.partition("@")[2]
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
def robots_of(family: str) -> list[str]:
    """The robots a family's draws can have: its ``robot`` law's choices, a literal, or the base's."""
    from ..task.scenario import load_scenario

    fam = load_family(family)
    law = fam.laws.get("robot")
    if isinstance(law, dict) and "choice" in law:
        weights = law.get("weights", [1] * len(law["choice"]))
        return sorted({r for r, w in zip(law["choice"], weights) if w > 0})
    if isinstance(law, str):
        return [law]
    return [load_scenario(fam.base).robot]
