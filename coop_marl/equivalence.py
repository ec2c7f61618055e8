"""Two ways of making an env, run side by side and compared on every number they give
(``docs/environment.md``, "Checking a wrapper or a fast path").

    from coop_marl import equivalence, parallel_env
    equivalence.check_parallel(lambda: parallel_env("faults8"), lambda: MyWrapper(parallel_env("faults8")), seeds=[0, 1])

:func:`check_parallel` steps two PettingZoo ``ParallelEnv`` s with the same actions through
whole episodes, one per seed, and compares the agents, observations, rewards, terminations,
truncations and infos of every reset and step. :func:`check_vector` does the same for two SB3
``VecEnv`` s over many episodes, their automatic resets, terminal observations and Monitor
records included. Both raise :class:`~coop_marl.errors.EquivalenceError` at the first number
that differs, naming the step, the agent and the key. Wall times (``qp_solve_time``, a Monitor
record's ``"t"``) are left out: they differ between any two runs.

The package runs them on its own paths: a ParallelEnv against itself, the vector engine
against the per-copy envs, over scenarios with events, arms that leave and join, train-split
draws, a price on messages and a team reward. Run them on your own wrapper or fast path.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from .errors import EquivalenceError

__all__ = ["WALL_TIMES", "check_parallel", "check_vector", "compare_infos"]

#: info keys that hold wall times, left out of every comparison
WALL_TIMES = ("qp_solve_time",)


def _same(x: Any, y: Any) -> bool:
    """Equal to the bit, NaNs in the same places; arrays, numbers, bools, dicts and sequences."""
    if isinstance(x, dict) or isinstance(y, dict):
        return isinstance(x, dict) and isinstance(y, dict) and x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    a, b = np.asarray(x), np.asarray(y)
    if a.shape != b.shape or a.dtype.kind != b.dtype.kind and not (a.dtype.kind in "iufb" and b.dtype.kind in "iufb"):
        return False
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def _timeless(info: dict, ignore: Iterable[str]) -> dict:
    out = {k: v for k, v in info.items() if k not in ignore}
    if isinstance(out.get("episode"), dict):  # SB3's Monitor record: its "t" is a wall time
        out["episode"] = {k: v for k, v in out["episode"].items() if k != "t"}
    return out


def compare_infos(a: dict, b: dict, where: str, ignore: Iterable[str] = WALL_TIMES) -> None:
    """Raise :class:`EquivalenceError` unless the infos ``a`` and ``b`` hold the same keys and
    values (all but ``ignore``'s keys and Monitor wall times)."""
    p, q = _timeless(a, ignore), _timeless(b, ignore)
    if p.keys() != q.keys():
        raise EquivalenceError(f"{where}: the info keys differ: {sorted(p.keys() - q.keys())} only in the first, "
                               f"{sorted(q.keys() - p.keys())} only in the second")
    for key in p:
        if not _same(p[key], q[key]):
            raise EquivalenceError(f"{where}: info {key!r} differs: {p[key]!r} against {q[key]!r}")


def _compare_dicts(name: str, a: dict, b: dict, where: str) -> None:
    if list(a) != list(b):
        raise EquivalenceError(f"{where}: the {name} are for agents {list(a)} against {list(b)}")
    for agent in a:
        if not _same(a[agent], b[agent]):
            raise EquivalenceError(f"{where}, {agent}: the {name} differ: {np.asarray(a[agent]).tolist()} against "
                                   f"{np.asarray(b[agent]).tolist()}")


def _seeds(seeds) -> list[int]:
    """``seeds`` as a list of whole numbers >= 0, or an error naming what it got."""
    try:
        out = list(seeds)
    except TypeError:
        raise EquivalenceError(f"check_parallel: seeds = {seeds!r}; expected a list of whole numbers >= 0 (one episode "
                               "each), e.g. seeds=[0, 1]") from None
    bad = [x for x in out if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 0]
    if bad or not out:
        raise EquivalenceError(f"check_parallel: seeds = {seeds!r}; expected a non-empty list of whole numbers >= 0 "
                               "(one episode each), e.g. seeds=[0, 1]")
    return out


def check_parallel(make_a: Callable[[], Any], make_b: Callable[[], Any], seeds: Iterable[int] = (0,),
                   policy: Callable[[dict], dict] | None = None, max_steps: int | None = None,
                   ignore: Iterable[str] = WALL_TIMES) -> int:
    """Step the ParallelEnvs ``make_a()`` and ``make_b()`` through one episode per seed with the
    same actions and raise :class:`EquivalenceError` at the first difference. Actions are
    ``policy(observations)`` of the first env's observations, or draws from its action spaces
    (seeded by the episode's seed). ``max_steps``: stop an episode there. Returns the steps
    compared; the envs are closed."""
    seeds = _seeds(seeds)
    env_a, env_b = make_a(), make_b()
    steps = 0
    try:
        for seed in seeds:
            obs_a, info_a = env_a.reset(seed=seed)
            obs_b, info_b = env_b.reset(seed=seed)
            where = f"seed {seed}, reset"
            _compare_dicts("observations", obs_a, obs_b, where)
            for agent in info_a:
                compare_infos(info_a[agent], info_b.get(agent, {}), f"{where}, {agent}", ignore)
            rng = np.random.default_rng(seed)
            t = 0
            while env_a.agents and (max_steps is None or t < max_steps):
                if list(env_a.agents) != list(env_b.agents):
                    raise EquivalenceError(f"seed {seed}, step {t}: the agents are {env_a.agents} against {env_b.agents}")
                if policy is not None:
                    actions = policy(obs_a)
                else:
                    actions = {}
                    for a in env_a.agents:
                        space = env_a.action_space(a)
                        actions[a] = rng.uniform(space.low, space.high).astype(space.dtype)
                t += 1
                where = f"seed {seed}, step {t}"
                out_a, out_b = env_a.step(actions), env_b.step(actions)
                for name, x, y in zip(("observations", "rewards", "terminations", "truncations"), out_a[:4], out_b[:4]):
                    _compare_dicts(name, x, y, where)
                if list(out_a[4]) != list(out_b[4]):
                    raise EquivalenceError(f"{where}: the infos are for agents {list(out_a[4])} against {list(out_b[4])}")
                for agent in out_a[4]:
                    compare_infos(out_a[4][agent], out_b[4][agent], f"{where}, {agent}", ignore)
                obs_a = out_a[0]
            if list(env_a.agents) != list(env_b.agents):
                raise EquivalenceError(f"seed {seed}, after step {t}: the agents are {env_a.agents} against {env_b.agents}")
            steps += t
    finally:
        env_a.close()
        env_b.close()
    return steps


def check_vector(make_a: Callable[[], Any], make_b: Callable[[], Any], steps: int, seed: int = 0,
                 ignore: Iterable[str] = WALL_TIMES, low: float = -1.0, high: float = 1.0) -> int:
    """Step the SB3 VecEnvs ``make_a()`` and ``make_b()`` (made with the same seed) with the same
    actions, uniform in [``low``, ``high``] from a generator seeded with ``seed``, for ``steps``
    steps after a reset, through their automatic resets, and raise :class:`EquivalenceError` at
    the first difference of observations, rewards, dones or infos (terminal observations and
    Monitor records included). Returns the episodes that ended in the first; the envs are closed."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise EquivalenceError(f"check_vector: steps = {steps!r}; expected a whole number >= 1 (the vector steps to compare)")
    vec_a, vec_b = make_a(), make_b()
    try:
        if vec_a.num_envs != vec_b.num_envs:
            raise EquivalenceError(f"the vector envs have {vec_a.num_envs} and {vec_b.num_envs} sub-envs")
        obs_a, obs_b = vec_a.reset(), vec_b.reset()
        if not _same(obs_a, obs_b):
            raise EquivalenceError(f"reset: the observations differ at {np.argwhere(np.asarray(obs_a) != np.asarray(obs_b))[:3].tolist()}")
        rng = np.random.default_rng(seed)
        ended = 0
        for t in range(1, steps + 1):
            actions = rng.uniform(low, high, (vec_a.num_envs, *vec_a.action_space.shape)).astype(np.float32)
            out_a, out_b = vec_a.step(actions), vec_b.step(actions)
            for name, x, y in zip(("observations", "rewards", "dones"), out_a[:3], out_b[:3]):
                if not _same(x, y):
                    rows = np.argwhere(np.asarray(x) != np.asarray(y))[:3].tolist()
                    raise EquivalenceError(f"step {t}: the {name} differ at {rows}")
            for k, (p, q) in enumerate(zip(out_a[3], out_b[3])):
                compare_infos(p, q, f"step {t}, sub-env {k}", ignore)
            ended += int(np.sum(out_a[2]))
    finally:
        vec_a.close()
        vec_b.close()
    return ended
