"""A native SB3 ``VecEnv`` over the arms of K scenario copies (parameter sharing).

    vec = coop_marl.vector_env("ring4", num_envs=8, mode="residual")   # 8 copies × 4 arms = 32 sub-envs
    model = PPO("MlpPolicy", vec)

Sub-env ``c·N + i`` is arm i of copy c. The copies are stepped together, in this process or
spread over ``workers`` processes; no SuperSuit layer sits between SB3 and the env.

SB3's conventions: when a copy's episode ends, every arm of it reports ``done`` with its
``terminal_observation`` (and ``TimeLimit.truncated`` on truncation) and the copy is reset at
once; the returned observation is the new episode's first. An arm outside the system (it left,
or joins later: ``faults8``) is a "dead" sub-env: zero observation, zero reward. Its life in the
system is one SB3 episode: ``done`` when it leaves (terminal observation: its last real one) and
``done`` again when it joins or the copy's episode ends (ending the dead stretch, terminal
observation zeros). Copy c's first reset is seeded with ``seed + c``; later resets continue
each copy's own RNG, so a seeded run is reproducible.

Modes (what the policy's action means):

* ``"residual"``: a ∈ [−1, 1]^m, u = Π(u_base + α·a⊙θ̇max) on ``base`` = ``"qp"`` or
  ``"qp_observer"`` (:class:`~coop_marl.learning.wrappers.ResidualWrapper`);
* ``"scratch"``: a ∈ [−1, 1]^m, u = Π(a⊙θ̇max): PPO from scratch through the same projection;
* ``"safety"``: a = joint velocities [rad/s], u = Π(a) (:class:`~coop_marl.learning.wrappers.SafetyWrapper`);
* ``"raw"``: the env itself, no projection.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Any

import numpy as np

from ..env import parallel_env
from ..errors import CoopMarlError
from ..task.scenario import Scenario, load_scenario
from .wrappers import ResidualWrapper, SafetyWrapper

__all__ = ["MODES", "ArmsVecEnv", "make_copy", "vector_env"]

MODES = ("residual", "scratch", "safety", "raw")


def make_copy(scenario: Scenario, mode: str, scale: float = 0.2, base: str | None = None):
    """One wrapped ParallelEnv of ``scenario`` for ``mode`` (see the module docstring)."""
    env = parallel_env(scenario)
    if mode == "residual":
        return ResidualWrapper(env, base=base or "qp", scale=scale)
    if mode == "scratch":
        return ResidualWrapper(env, base="zero", scale=1.0)
    if mode == "safety":
        return SafetyWrapper(env)
    return env


class _Copies:
    """K copies stepped in one process: the engine of :class:`ArmsVecEnv` and of each worker."""

    def __init__(self, scenario: Scenario, count: int, mode: str, scale: float, base: str | None):
        self.envs = [make_copy(scenario, mode, scale, base) for _ in range(count)]
        first = self.envs[0]
        self.agents = list(first.possible_agents)
        self.n = len(self.agents)
        self.obs_space = first.observation_space(self.agents[0])
        self.act_space = first.action_space(self.agents[0])
        self._zeros = np.zeros(self.obs_space.shape, dtype=np.float32)
        self.alive = np.zeros((count, self.n), dtype=bool)

    def reset(self, seeds: list[int | None]) -> np.ndarray:
        out = np.zeros((len(self.envs), self.n, *self.obs_space.shape), dtype=np.float32)
        for c, (env, seed) in enumerate(zip(self.envs, seeds)):
            out[c] = self._reset_copy(c, env, seed)
        return out.reshape(len(self.envs) * self.n, -1)

    def _reset_copy(self, c: int, env, seed: int | None) -> np.ndarray:
        obs, _ = env.reset(seed=seed)
        rows = np.zeros((self.n, *self.obs_space.shape), dtype=np.float32)
        self.alive[c] = False
        for k, a in enumerate(self.agents):
            if a in obs:
                rows[k] = obs[a]
                self.alive[c, k] = True
        return rows

    def step(self, actions: np.ndarray):
        count, n = len(self.envs), self.n
        actions = actions.reshape(count, n, -1)
        obs_out = np.zeros((count, n, *self.obs_space.shape), dtype=np.float32)
        rewards = np.zeros((count, n), dtype=np.float32)
        dones = np.zeros((count, n), dtype=bool)
        infos: list[dict] = [{} for _ in range(count * n)]
        for c, env in enumerate(self.envs):
            live = env.unwrapped.agents
            index = env.unwrapped.agent_index
            obs, rew, term, trunc, info = env.step({a: actions[c, index[a]] for a in live})
            for a, o in obs.items():
                k = index[a]
                obs_out[c, k] = o
                rewards[c, k] = rew[a]
                infos[c * n + k] = dict(info[a])
                if not self.alive[c, k]:  # it joined: its dead stretch ends here
                    dones[c, k] = True
                    infos[c * n + k]["terminal_observation"] = self._zeros
                    self.alive[c, k] = True
            for a in list(term):
                k = index[a]
                if term[a] or trunc[a]:
                    dones[c, k] = True
                    infos[c * n + k]["terminal_observation"] = obs_out[c, k].copy()
                    infos[c * n + k]["TimeLimit.truncated"] = bool(trunc[a] and not term[a])
                    self.alive[c, k] = False
                    obs_out[c, k] = 0.0
            if not env.unwrapped.agents:  # the copy's episode is over: every dead stretch ends too
                for k in np.flatnonzero(~dones[c]):
                    dones[c, k] = True
                    infos[c * n + k]["terminal_observation"] = self._zeros
                obs_out[c] = self._reset_copy(c, env, None)
        return obs_out.reshape(count * n, -1), rewards.ravel(), dones.ravel(), infos

    def call(self, method: str, *args, **kwargs) -> list:
        return [getattr(env.unwrapped, method)(*args, **kwargs) for env in self.envs]

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(remote, parent, scenario, count, mode, scale, base) -> None:
    parent.close()
    copies = _Copies(scenario, count, mode, scale, base)
    remote.send((copies.n, copies.obs_space, copies.act_space))
    try:
        while True:
            cmd, arg = remote.recv()
            if cmd == "step":
                remote.send(copies.step(arg))
            elif cmd == "reset":
                remote.send(copies.reset(arg))
            elif cmd == "call":
                remote.send(copies.call(arg[0], *arg[1], **arg[2]))
            elif cmd == "close":
                copies.close()
                remote.send(None)
                break
    except (EOFError, KeyboardInterrupt):
        copies.close()


def _vec_env_base():
    from stable_baselines3.common.vec_env import VecEnv

    return VecEnv


class ArmsVecEnv(_vec_env_base()):
    """SB3 VecEnv over the arms of ``num_envs`` copies of a scenario; build it with :func:`vector_env`."""

    def __init__(self, scenario: Scenario, num_envs: int, mode: str = "residual", scale: float = 0.2,
                 base: str | None = None, workers: int = 0):
        if mode not in MODES:
            raise CoopMarlError(f"vector_env mode = {mode!r}; expected one of {list(MODES)}")
        if base is not None and mode != "residual":
            raise CoopMarlError(f"base = {base!r} is for mode 'residual'; mode {mode!r} has no base policy")
        if not isinstance(num_envs, int) or num_envs < 1:
            raise CoopMarlError(f"num_envs = {num_envs!r} must be a positive integer (the number of scenario copies)")
        if not isinstance(workers, int) or not 0 <= workers <= num_envs:
            raise CoopMarlError(f"workers = {workers!r} must be an integer in 0..num_envs ({num_envs}); 0 steps every copy here")
        self.copies_count, self.scenario = num_envs, scenario
        self._local: _Copies | None = None
        self._remotes: list = []
        self._procs: list = []
        if workers == 0:
            self._local = _Copies(scenario, num_envs, mode, scale, base)
            n, obs_space, act_space = self._local.n, self._local.obs_space, self._local.act_space
            self._split = [num_envs]
        else:
            ctx = mp.get_context("spawn")
            self._split = [len(part) for part in np.array_split(np.arange(num_envs), workers)]
            for count in self._split:
                remote, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(child, remote, scenario, count, mode, scale, base), daemon=True)
                proc.start()
                child.close()
                self._remotes.append(remote)
                self._procs.append(proc)
            n, obs_space, act_space = self._remotes[0].recv()
            for r in self._remotes[1:]:
                r.recv()
        self.arms = n
        self._actions: np.ndarray | None = None
        super().__init__(num_envs * n, obs_space, act_space)

    # --- the VecEnv interface ------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int]:
        """Copy c's next reset uses ``seed + c`` (one seed per copy, shared by its arms)."""
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - self.copies_count))
        self._seeds = [seed + i // self.arms for i in range(self.num_envs)]
        return [seed + c for c in range(self.copies_count)]

    def reset(self):
        seeds = [self._seeds[c * self.arms] for c in range(self.copies_count)]
        self._reset_seeds()
        if self._local is not None:
            return self._local.reset(seeds)
        start = 0
        for remote, count in zip(self._remotes, self._split):
            remote.send(("reset", seeds[start : start + count]))
            start += count
        return np.concatenate([r.recv() for r in self._remotes])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        actions = self._actions.reshape(self.copies_count, self.arms, -1)
        if self._local is not None:
            obs, rewards, dones, infos = self._local.step(actions)
            return obs, rewards, dones, infos
        start = 0
        for remote, count in zip(self._remotes, self._split):
            remote.send(("step", actions[start : start + count]))
            start += count
        parts = [r.recv() for r in self._remotes]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]), [i for p in parts for i in p[3]])

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
        for remote in self._remotes:
            remote.send(("close", None))
            remote.recv()
        for proc in self._procs:
            proc.join(timeout=10)
        self._remotes, self._procs = [], []

    def copy_method(self, method: str, *args, **kwargs) -> list:
        """Call ``method`` of every copy's base env (``CoopArmsEnv``); one result per copy."""
        if self._local is not None:
            return self._local.call(method, *args, **kwargs)
        for remote in self._remotes:
            remote.send(("call", (method, args, kwargs)))
        return [x for r in self._remotes for x in r.recv()]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        values = {"render_mode": None}.get(attr_name)
        return [values for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise CoopMarlError(f"ArmsVecEnv.set_attr({attr_name!r}): the arms of a copy share one env; set it on the scenario")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        per_copy = self.copy_method(method_name, *method_args, **method_kwargs)
        return [per_copy[i // self.arms] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]


def vector_env(scenario: str | Scenario = "ring4", num_envs: int = 1, mode: str = "residual", *, scale: float = 0.2,
               base: str | None = None, workers: int = 0, seed: int | None = None, **overrides: Any) -> ArmsVecEnv:
    """K = ``num_envs`` copies of ``scenario`` as one SB3 VecEnv of K·N sub-envs (one per arm).

    Args:
        scenario: a bundled name, a TOML path or a Scenario; ``overrides`` as for
            :func:`coop_marl.parallel_env`.
        num_envs: K, the number of copies.
        mode: ``"residual"``, ``"scratch"``, ``"safety"`` or ``"raw"`` (module docstring).
        scale: α of the residual (``"residual"`` only).
        base: the residual's QP, ``"qp"`` (default) or ``"qp_observer"``.
        workers: processes to spread the copies over (0: step them all in this process).
        seed: copy c's first reset uses ``seed + c`` (also settable with ``vec.seed``).
    """
    vec = ArmsVecEnv(load_scenario(scenario, **overrides), num_envs, mode, scale, base, workers)
    if seed is not None:
        vec.seed(seed)
    return vec

