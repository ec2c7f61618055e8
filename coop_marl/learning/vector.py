"""A native SB3 ``VecEnv`` over the arms of K scenario copies (parameter sharing).

    vec = coop_marl.vector_env("ring4", num_envs=8, mode="residual")   # 8 copies × 4 arms = 32 sub-envs
    model = PPO("MlpPolicy", vec)

Sub-env ``c·N + i`` is arm i of copy c (``vec.offsets[c] + i`` when a mix of scenarios gives
copies of different sizes). The copies are stepped together in this process, or shared out
between it and ``workers`` worker processes that step in parallel; no SuperSuit layer sits
between SB3 and the env. Where it serves the mode, a process steps its copies as one system
(``engine``: :class:`~coop_marl.engine.VectorSystem`, each compiled pass once per vector step),
else each copy as its own wrapped env; the transitions are the same bit for bit.

SB3's conventions: when a copy's episode ends, every arm of it reports ``done`` with its
``terminal_observation`` (and ``TimeLimit.truncated`` on truncation) and the copy is reset at
once; the returned observation is the new episode's first. An arm outside the system (it left,
or joins later: ``faults8``) is a "dead" sub-env: zero observation, zero reward. Its life in the
system is one SB3 episode: ``done`` when it leaves (terminal observation: its last real one) and
``done`` again when it joins or the copy's episode ends (ending the dead stretch, terminal
observation zeros). Copy c's first reset is seeded with ``seed + c``; later resets continue
each copy's own RNG, so a seeded run is reproducible. When an arm's life ends, its info holds
SB3's Monitor record ``info["episode"] = {"r": return, "l": length, "t": seconds}``, so SB3
logs ``rollout/ep_rew_mean`` (a dead stretch is no episode and has none).

Modes (what the policy's action means):

* ``"residual"``: a ∈ [−1, 1]^m, u = Π(u_base + α·a⊙θ̇max) on ``base`` = ``"qp"`` or
  ``"qp_observer"`` (:class:`~coop_marl.learning.wrappers.ResidualWrapper`);
* ``"scratch"``: a ∈ [−1, 1]^m, u = Π(a⊙θ̇max): PPO from scratch through the same projection;
* ``"safety"``: a = joint velocities [rad/s], u = Π(a) (:class:`~coop_marl.learning.wrappers.SafetyWrapper`);
* ``"raw"``: the env itself, no projection;
* ``"gate"``: a ∈ [−1, 1], a learned send gate on ``qp_event``: the arms move by its command and
  each moves its own event threshold by 10^(−α·a) (:class:`~coop_marl.learning.wrappers.GateAdapter`;
  α, the reach in decades, defaults to 1).

``send=True`` (modes ``"residual"`` and ``"scratch"``): every action gets one more entry, the
arm's decision to send this step's message (> 0 sends), and every observation ends with what
the send mode observes (message ages, steps since sending, the message's drift;
``docs/network.md``).
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Any

import numpy as np

from ..env import check_seed, parallel_env
from ..errors import ActionError, CoopMarlError
from ..system import reusing
from ..task.rewards import action_penalty
from ..task.scenario import Scenario, load_scenario
from .lives import CopyLives
from .randomise import TrainSplit, is_split, parse_split
from .wrappers import GateWrapper, ResidualWrapper, SafetyWrapper

__all__ = ["MODES", "ArmsVecEnv", "make_copy", "shares", "vector_env"]

MODES = ("residual", "scratch", "safety", "raw", "gate")
#: the residual's α, or the gate's reach in decades, when none is given
DEFAULT_SCALE = {"gate": 1.0}


def make_copy(scenario: Scenario, mode: str, scale: float = 0.2, base: str | None = None, space: str = "joint",
              send: bool = False):
    """One wrapped ParallelEnv of ``scenario`` for ``mode`` (see the module docstring; ``"raw"``
    with ``send``: the env in ``action_mode="send"``)."""
    if mode == "raw" and send:
        return parallel_env(scenario, action_mode="send")
    if send and mode not in ("residual", "scratch"):
        raise CoopMarlError(f"send = True is for modes 'residual', 'scratch' and 'raw'; mode {mode!r} "
                            + ("decides sending by its gate already" if mode == "gate" else "acts without a send decision"))
    env = parallel_env(scenario)
    if mode == "residual":
        return ResidualWrapper(env, base=base or "qp", scale=scale, space=space, send=send)
    if mode == "scratch":
        return ResidualWrapper(env, base="zero", scale=1.0, send=send)
    if mode == "gate":
        return GateWrapper(env, base=base or "qp_event", reach=scale)
    if mode == "safety":
        return SafetyWrapper(env)
    return env


class _Copies(CopyLives):
    """Copies stepped in one process (each of its own scenario, the same spaces): the engine of
    :class:`ArmsVecEnv` and of each worker. Sub-env ``offsets[c] + i`` is arm i of copy c."""

    def __init__(self, scenarios: list, mode: str, scale: float, base: str | None, action_penalty: float = 0.0,
                 critic_state: bool = False, space: str = "joint", send: bool = False):
        # a copy is a Scenario, or (TrainSplit, copy index): drawn anew at every reset (coop_marl.learning.randomise)
        self._make = (mode, scale, base, space, send)
        self.sources = [(s[0], s[1], s[0].draw(s[1]).num_arms, 0) if isinstance(s, tuple) else None for s in scenarios]
        self.envs = [make_copy(s[0].draw(s[1]) if isinstance(s, tuple) else s, mode, scale, base, space, send) for s in scenarios]
        self._in_place = isinstance(self.envs[0], ResidualWrapper)  # its step_rows takes the rows to write
        self.action_penalty = float(action_penalty)
        first = self.envs[0]
        self.start_lives(first.observation_space(first.possible_agents[0]), [len(env.possible_agents) for env in self.envs],
                         critic_state, lists=True)
        self.act_space = first.action_space(first.possible_agents[0])
        self._starts = [int(x) for x in self.offsets[:-1]]
        self._all_alive = [False] * len(self.envs)  # whether every arm of copy c is alive (then no join can happen)

    def reset(self, seeds: list[int | None]) -> np.ndarray:
        if seeds and seeds[0] is not None:
            self._seed_offset = int(seeds[0])  # a seeded run: its redrawn copies' resets follow from its seed
        out = np.zeros((self.total, *self.obs_space.shape), dtype=np.float32)
        for c, (env, seed) in enumerate(zip(self.envs, seeds)):
            out[self.offsets[c] : self.offsets[c + 1]] = self._reset_copy(c, env, seed)
        return self._with_team(out)

    def _reset_copy(self, c: int, env, seed: int | None) -> np.ndarray:
        obs, _ = env.reset(seed=seed)
        rows = np.zeros((self.sizes[c], *self.obs_space.shape), dtype=np.float32)
        lo = self.offsets[c]
        for k, a in enumerate(env.possible_agents):
            self.alive[lo + k] = a in obs
            if a in obs:
                rows[k] = obs[a]
        self._all_alive[c] = len(obs) == len(env.possible_agents)
        self._return[lo : lo + len(rows)] = [0.0] * len(rows)
        self._length[lo : lo + len(rows)] = [0] * len(rows)
        return rows

    def step(self, actions: np.ndarray):
        actions = actions.reshape(self.total, -1)
        obs_out = np.zeros((self.total, *self.obs_space.shape), dtype=np.float32)
        rewards = np.zeros(self.total, dtype=np.float32)
        dones = np.zeros(self.total, dtype=bool)
        infos: list[dict] = [{} for _ in range(self.total)]
        for c, env in enumerate(self.envs):
            lo = self._starts[c]
            raw = env.unwrapped
            every = raw.possible_agents
            mine = actions[lo : lo + len(every)] if raw.agents == every else actions[lo + raw.live_arms]
            if self._in_place:  # the wrapper writes this copy's rows of obs_out itself (zeros where no arm reports)
                r = env.step_rows(mine, out=obs_out[lo : lo + len(every)])
            else:
                r = env.step_rows(mine)
            arms = r.arms
            whole = len(arms) == len(every) and r.agents == every  # the common case: slices, no index arrays
            rows = slice(lo, lo + len(every)) if whole else lo + arms
            if not self._in_place:
                obs_out[rows] = r.observations if whole else r.observations[arms]
            got = r.rewards if whole else r.rewards[arms]
            if self.action_penalty and len(arms):  # the training reward's price on acting: c·mean(a²)
                got = got - action_penalty(self.action_penalty, actions[rows])
            rewards[rows] = got
            ids = range(lo, lo + len(every)) if whole else rows.tolist()
            joined = [k for k in ids if not self.alive[k]] if not self._all_alive[c] else []
            for k, a, x in zip(ids, r.agents, got.tolist()):
                infos[k] = r.infos[a]  # a fresh dict every step: ours to extend
                self._return[k] += x
                self._length[k] += 1
            for k in joined:  # it joined: its dead stretch ends here
                dones[k] = True
                infos[k]["terminal_observation"] = self._dead
                self.alive[k] = True
            ended = arms if r.truncated else arms[r.terminated[arms]]
            team = None  # this step's team state, made at the first life that ends (before any arm leaves it)
            for i in ended.tolist():
                k = lo + i
                dones[k] = True
                last = obs_out[k].copy()
                if self.critic_state and team is None:
                    team = self.team(c, obs_out)
                infos[k]["terminal_observation"] = last if team is None else np.concatenate([last, team])
                infos[k]["TimeLimit.truncated"] = bool(r.truncated and not r.terminated[i])
                self._end_life(k, infos[k])
                self.alive[k] = False
                self._all_alive[c] = False
                obs_out[k] = 0.0
            if not raw.agents:  # the copy's episode is over: every dead stretch ends too
                hi = self.offsets[c + 1]
                for k in lo + np.flatnonzero(~dones[lo:hi]):
                    dones[k] = True
                    infos[k]["terminal_observation"] = self._dead
                seed = None
                if self.sources[c] is not None:  # a train split: the copy's next draw, in a world of its own
                    env, seed = self._redraw(c)
                obs_out[lo:hi] = self._reset_copy(c, env, seed)
        return self._with_team(obs_out), rewards, dones, infos

    def _redraw(self, c: int):
        """Copy c's next scenario of its train split (same robot and arm count), its env built
        anew over the old one's world where that is kinematic (``reusing``); and the reset seed
        of that episode (its train seed: a seeded run replays)."""
        split, copy, arms, episode = self.sources[c]
        episode += 1
        self.sources[c] = (split, copy, arms, episode)
        old = self.envs[c]
        with reusing(old.unwrapped.system.detach_world()):  # a kinematic world of the same arms is moved, not built again
            self.envs[c] = make_copy(split.draw(copy, episode, arms), *self._make)
        old.close()
        return self.envs[c], split.seed(copy, episode) + self._seed_offset

    #: added to a redrawn copy's reset seed (the vector env's seed: runs of other seeds see other resets)
    _seed_offset = 0

    def call(self, method: str, *args, **kwargs) -> list:
        return [getattr(env.unwrapped, method)(*args, **kwargs) for env in self.envs]

    def scenarios_now(self) -> list[Scenario]:
        """The scenario each copy runs now (a train split's copies: its current draw)."""
        return [env.unwrapped.scenario for env in self.envs]

    def close(self) -> None:
        for env in self.envs:
            env.close()


#: how a vector env steps its copies: "system" one VectorSystem (coop_marl.engine), "copies" each its own env,
#: "auto" the system where it serves the mode and scenarios (:func:`~coop_marl.learning.batched.batched_unsupported`)
ENGINES = ("auto", "system", "copies")


def engine_for(scenarios: list, mode: str, scale: float, base: str | None, action_penalty: float, critic_state: bool,
               space: str, send: bool, engine: str = "auto"):
    """The engine that steps ``scenarios``' copies in one process (see :data:`ENGINES`)."""
    from .batched import BatchedCopies, batched_unsupported

    if engine not in ENGINES:
        raise CoopMarlError(f"engine = {engine!r}; expected one of {list(ENGINES)}")
    why = batched_unsupported(scenarios, mode, base, space) if engine != "copies" else "asked for"
    if engine == "system" and why:
        raise CoopMarlError(f"engine = 'system' cannot step these copies: {why}; pass engine='auto' or 'copies'")
    if why:
        return _Copies(scenarios, mode, scale, base, action_penalty, critic_state, space, send)
    return BatchedCopies(scenarios, mode, scale, base, action_penalty, critic_state, space, send)


def _worker(remote, parent, scenarios, mode, scale, base, action_penalty, critic_state, space, send, engine) -> None:
    """A worker process's loop. Each command gets one reply, ``("ok", value)`` or ``("error", exception)``:
    an error in its copies (a bad action) goes back to the training process, which raises it, and
    the worker goes on."""
    parent.close()
    copies = engine_for(scenarios, mode, scale, base, action_penalty, critic_state, space, send, engine)
    remote.send((copies.total, copies.out_space, copies.act_space))
    commands = {"step": copies.step, "reset": copies.reset, "call": lambda a: copies.call(a[0], *a[1], **a[2]),
                "scenarios": lambda _: copies.scenarios_now()}
    try:
        while True:
            cmd, arg = remote.recv()
            if cmd == "close":
                copies.close()
                remote.send(("ok", None))
                break
            try:
                reply = ("ok", commands[cmd](arg))
            except Exception as exc:  # noqa: BLE001 (sent back whole, raised there)
                reply = ("error", exc)
            try:
                remote.send(reply)
            except Exception as exc:  # noqa: BLE001 (the error or the value does not pickle: its text does)
                remote.send(("error", CoopMarlError(f"a vector_env worker's reply to {cmd!r} could not be sent back: "
                                                    f"{type(exc).__name__}: {exc}")))
    except (EOFError, KeyboardInterrupt):
        copies.close()


def _vec_env_base():
    """SB3's VecEnv; without SB3 (the core install) a placeholder, so that the package imports."""
    try:
        from stable_baselines3.common.vec_env import VecEnv
    except ImportError:
        return object
    return VecEnv


def _check_arguments(mode: str, space: str, base: str | None, send: bool, engine: str, num_envs, action_penalty, workers) -> None:
    """Refuse :func:`vector_env`'s arguments that do not fit together, naming each."""
    if mode not in MODES:
        raise CoopMarlError(f"vector_env mode = {mode!r}; expected one of {list(MODES)}")
    if space != "joint" and mode != "residual":
        raise CoopMarlError(f"space = {space!r} is for mode 'residual'; mode {mode!r} acts in the joint space")
    if base is not None and mode not in ("residual", "gate"):
        raise CoopMarlError(f"base = {base!r} is for mode 'residual'; mode {mode!r} has no base policy")
    if send and mode not in ("residual", "scratch"):
        raise CoopMarlError(f"send = True is for modes 'residual' and 'scratch' (the action's send entry); mode {mode!r} "
                            + ("decides sending by its gate already" if mode == "gate" else "acts without a send decision"))
    if engine not in ENGINES:
        raise CoopMarlError(f"vector_env engine = {engine!r}; expected one of {list(ENGINES)}")
    if not isinstance(num_envs, int) or num_envs < 1:
        raise CoopMarlError(f"num_envs = {num_envs!r} must be a positive integer (the number of scenario copies)")
    if isinstance(action_penalty, bool) or not isinstance(action_penalty, (int, float)) or not action_penalty >= 0:
        raise CoopMarlError(f"action_penalty = {action_penalty!r} must be a number >= 0 (the reward's price c·mean(a²) on "
                            "an arm's action; 0: none)")
    if not isinstance(workers, int) or not 0 <= workers <= num_envs:
        raise CoopMarlError(f"workers = {workers!r} must be an integer in 0..num_envs ({num_envs}); 0 steps every copy here")


class ArmsVecEnv(_vec_env_base()):
    """SB3 VecEnv over the arms of ``num_envs`` scenario copies; build it with :func:`vector_env`.

    ``scenarios``: one scenario, or several that copy c cycles through (``scenarios[c % S]``):
    a mix must share the robot and the observation width (the neighbour slots).
    """

    def __init__(self, scenarios: Scenario | list[Scenario], num_envs: int, mode: str = "residual", scale: float | None = None,
                 base: str | None = None, workers: int = 0, action_penalty: float = 0.0, critic_state: bool = False,
                 space: str = "joint", send: bool = False, engine: str = "auto"):
        if type(self).__mro__[1] is object:
            raise CoopMarlError("coop_marl.vector_env is a stable-baselines3 VecEnv and needs it: pip install 'coop-marl[rl]'")
        _check_arguments(mode, space, base, send, engine, num_envs, action_penalty, workers)
        if scale is None:
            scale = DEFAULT_SCALE.get(mode, 0.2)
        self.engine = engine
        mix = [scenarios] if isinstance(scenarios, (Scenario, TrainSplit)) else list(scenarios)
        if not mix:
            raise CoopMarlError("vector_env got no scenario; pass a name, a path, a Scenario or a list of them")
        check_mix([s.draw(0) if isinstance(s, TrainSplit) else s for s in mix])
        self.scenarios = mix
        self.scenario = mix[0] if isinstance(mix[0], Scenario) else mix[0].draw(0)
        #: what a policy trained on it acts through (:meth:`policy_config`)
        self.mode, self.scale, self.base, self.space, self.critic_state = mode, scale, base, space, critic_state
        self.send = bool(send)
        # copy c: a scenario, or its train split with the copy's index (its draws: coop_marl.learning.randomise)
        per_copy = [(mix[c % len(mix)], c) if isinstance(mix[c % len(mix)], TrainSplit) else mix[c % len(mix)]
                    for c in range(num_envs)]
        self.copies_count = num_envs
        #: the number of arms of each copy and where its sub-envs start
        self.sizes = [s[0].draw(s[1]).num_arms if isinstance(s, tuple) else s.num_arms for s in per_copy]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(int)
        self._local: _Copies | None = None
        self._remotes: list = []
        self._procs: list = []
        #: how many copies each process steps: this one first (its share), then each worker's
        self._split = shares(num_envs, workers)
        mine = self._split[0]
        if mine:
            self._local = engine_for(per_copy[:mine], mode, scale, base, action_penalty, critic_state, space, send, engine)
            obs_space, act_space = self._local.out_space, self._local.act_space
        if workers:
            obs_space, act_space = self._start_workers(per_copy, workers, (mode, scale, base, action_penalty, critic_state, space,
                                                                         send, engine))
        self.critic_state = bool(critic_state)
        #: the width of an arm's own observation: all of it, or its first columns with ``critic_state``
        self.actor_dim = int(obs_space.shape[0]) // (3 if critic_state else 1)
        self._actions: np.ndarray | None = None
        self._seeds_per_copy: list[int | None] = [None] * num_envs
        super().__init__(int(self.offsets[-1]), obs_space, act_space)

    def _start_workers(self, per_copy: list, workers: int, make: tuple) -> tuple:
        """Start the worker processes, each stepping its share of ``per_copy`` (made with ``make``:
        mode, scale, base, action_penalty, critic_state, space, send, engine); returns their
        observation and action spaces."""
        ctx = mp.get_context("spawn")
        start = self._split[0]
        for count in self._split[1:]:
            remote, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, remote, per_copy[start : start + count], *make),
                               daemon=True)
            start += count
            proc.start()
            child.close()
            self._remotes.append(remote)
            self._procs.append(proc)
        try:
            _, obs_space, act_space = self._remotes[0].recv()
            for r in self._remotes[1:]:
                r.recv()
        except (EOFError, ConnectionResetError):
            for proc in self._procs:
                proc.kill()
                proc.join(timeout=10)
            if self._local is not None:
                self._local.close()
            raise CoopMarlError(
                f"the {workers} worker processes of vector_env(workers={workers}) ended before they started: their start "
                "method (spawn) imports the script that made the vector env again, so that script must make it under "
                "`if __name__ == \"__main__\":`; add that guard, or pass workers=0 (every copy in this process)"
            ) from None
        return obs_space, act_space

    @property
    def arms(self) -> int:
        """Arms per copy (one scenario; a mix of sizes has :attr:`sizes`)."""
        if len(set(self.sizes)) > 1:
            raise CoopMarlError(f"the copies have {sorted(set(self.sizes))} arms; read vec.sizes and vec.offsets")
        return self.sizes[0]

    # --- the VecEnv interface ------------------------------------------------------------------
    def policy_config(self) -> dict:
        """What a policy trained on these copies acts through and on, as a checkpoint records it
        (:func:`coop_marl.learning.learned.save_policy`): mode, base, scale, residual space, robot,
        neighbour slots and the scenarios."""
        from ..sim.robots import get_robot

        if self.mode not in ("residual", "scratch", "gate"):
            raise CoopMarlError(f"a policy trained in mode {self.mode!r} has no checkpoint format: it acts without the "
                                "safety projection's record (mode 'residual', 'scratch' or 'gate' make one)")
        base = {"residual": self.base or "qp", "gate": self.base or "qp_event"}.get(self.mode, "zero")
        extra = {"send": True} if self.send else {}
        return {"mode": self.mode, "base": base, **extra,
                "scale": float(self.scale) if self.mode in ("residual", "gate") else 1.0,
                "residual_space": self.space, "robot": get_robot(self.scenario.robot).name,
                "neighbor_slots": neighbor_slots(self.scenario), "trained_on": [s.name for s in self.scenarios],
                "critic_state": self.critic_state}

    def seed(self, seed: int | None = None) -> list[int]:
        """Copy c's next reset uses ``seed + c``. Returns one seed per sub-env (SB3's convention):
        an arm's is its copy's, since the arms of one copy share its world."""
        check_seed(seed, "vector_env.seed")
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - self.copies_count))
        self._seeds_per_copy = [seed + c for c in range(self.copies_count)]
        self._seeds = [seed + c for c, n in enumerate(self.sizes) for _ in range(n)]
        return list(self._seeds)

    def _each(self, messages: list[tuple], here) -> list:
        """Send worker k ``messages[k]``, run ``here(self._local)`` on this process's share meanwhile,
        then take every worker's reply: all of them even after an error, so that the pipes stay in
        step, and raise the first error (this process's, then the workers' in order). Returns the
        results in copy order: this process's share first (when it has copies), then each worker's."""
        sent = []
        for remote, message in zip(self._remotes, messages):
            try:
                remote.send(message)
                sent.append(True)
            except (BrokenPipeError, ConnectionResetError):
                sent.append(False)
        error, results = None, []
        if self._local is not None:
            try:
                results.append(here(self._local))
            except Exception as exc:  # noqa: BLE001 (raised below, once the workers have replied)
                error = exc
        for k, remote in enumerate(self._remotes):
            try:
                if not sent[k]:
                    raise EOFError
                status, value = remote.recv()
            except (EOFError, ConnectionResetError):
                status, value = "error", CoopMarlError(f"vector_env's worker process {k + 1} of {len(self._remotes)} ended "
                                                       "unexpectedly (killed, or out of memory); make the vector env anew")
            if status == "error":
                error = error or value
            results.append(value)
        if error is not None:
            raise error
        return results

    def _per_worker(self, rows) -> list:
        """``rows(first, count)`` for each worker's copies, in order."""
        out, start = [], self._split[0]
        for count in self._split[1:]:
            out.append(rows(start, count))
            start += count
        return out

    def reset(self):
        seeds, self._seeds_per_copy = self._seeds_per_copy, [None] * self.copies_count
        self._reset_seeds()
        mine = self._split[0]
        sends = self._per_worker(lambda start, count: ("reset", seeds[start : start + count]))
        return np.concatenate(self._each(sends, lambda local: local.reset(seeds[:mine])))

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        expected = (self.num_envs, *self.action_space.shape)
        if actions.shape != expected:
            raise ActionError(f"vector_env.step: actions of shape {actions.shape}; expected {expected}, one row per arm of "
                              f"every copy (num_envs = {self.num_envs} arms in all, in the order of the observations' rows)")
        self._actions = actions

    def step_wait(self):
        actions = self._actions
        if not self._remotes:
            return self._local.step(actions)
        off = self.offsets
        sends = self._per_worker(lambda start, count: ("step", actions[off[start] : off[start + count]]))
        # this process steps its share while the workers step theirs
        parts = self._each(sends, lambda local: local.step(actions[: off[self._split[0]]]))
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]), [i for p in parts for i in p[3]])

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
        for remote in self._remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (EOFError, ConnectionResetError, BrokenPipeError):
                pass  # that worker has ended already
        for proc in self._procs:
            proc.join(timeout=10)
        self._remotes, self._procs = [], []

    def copy_method(self, method: str, *args, **kwargs) -> list:
        """Call ``method`` of every copy's base env (``CoopArmsEnv``; with the system engine, the
        copy's :class:`~coop_marl.system.ArmSystem`, which has ``state``, ``observations`` and
        ``local_view`` by arm index); one result per copy."""
        parts = self._each([("call", (method, args, kwargs))] * len(self._remotes), lambda local: local.call(method, *args, **kwargs))
        return [x for part in parts for x in part]

    def copy_scenarios(self) -> list[Scenario]:
        """The scenario every copy runs now, in copy order (a train split's copies: the draw of
        their current episode)."""
        parts = self._each([("scenarios", None)] * len(self._remotes), lambda local: local.scenarios_now())
        return [x for part in parts for x in part]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        values = {"render_mode": None}.get(attr_name)
        return [values for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise CoopMarlError(f"ArmsVecEnv.set_attr({attr_name!r}): the arms of a copy share one env; set it on the scenario")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        per_copy = self.copy_method(method_name, *method_args, **method_kwargs)
        copy_of = np.searchsorted(self.offsets, np.arange(self.num_envs), side="right") - 1
        return [per_copy[copy_of[i]] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]


def shares(num_envs: int, workers: int) -> list[int]:
    """How many of ``num_envs`` copies each process steps with ``workers`` worker processes:
    this process's share first, then each worker's. The copies are split as evenly as
    possible into ``workers + 1`` shares, the larger ones first; with ``workers = num_envs``
    every copy goes to a worker and this process steps none."""
    counts = [len(part) for part in np.array_split(np.arange(num_envs), workers + 1)]
    return [0] + counts[:-1] if counts[-1] == 0 else counts


def neighbor_slots(s: Scenario) -> int:
    """The neighbour slots of ``s``'s observations (as its env computes them)."""
    from ..task.topology import build_graph
    from ..views.observation import slots_for

    t = s.topology
    return slots_for(s.neighbor_slots, build_graph(t.kind, s.num_arms, edges=t.edges, rows=t.rows, p=t.p,
                                                  seed=t.seed, hub=t.hub).max_degree)


def check_mix(mix: list[Scenario]) -> None:
    """The scenarios of one vector env share the robot and the observation's neighbour slots."""
    from ..sim.robots import get_robot

    slots = neighbor_slots
    first, first_slots = mix[0], slots(mix[0])
    for s in mix[1:]:
        if get_robot(s.robot).name != get_robot(first.robot).name:
            raise CoopMarlError(f"a vector env's scenarios share one robot: {first.name!r} has the {first.robot}, "
                                f"{s.name!r} the {s.robot}; train one policy per robot")
        if slots(s) != first_slots:
            raise CoopMarlError(f"a vector env's scenarios share the observation width: {first.name!r} has "
                                f"{first_slots} neighbour slots, {s.name!r} {slots(s)}; set neighbor_slots to one value")


def vector_env(scenario: str | Scenario | list = "ring4", num_envs: int = 1, mode: str = "residual", *,
               scale: float | None = None, base: str | None = None, workers: int = 0, seed: int | None = None,
               action_penalty: float = 0.0, critic_state: bool = False, space: str = "joint", send: bool = False,
               engine: str = "auto", **overrides: Any) -> ArmsVecEnv:
    """K = ``num_envs`` copies of ``scenario`` as one SB3 VecEnv of K·N sub-envs (one per arm).

    Args:
        scenario: a bundled name, a TOML path or a Scenario, or a list of them (copy c runs
            ``scenario[c % len(scenario)]``: a mix, same robot); ``overrides`` as for
            :func:`coop_marl.parallel_env`, applied to each.
        num_envs: K, the number of copies.
        mode: ``"residual"``, ``"scratch"``, ``"safety"``, ``"raw"`` or ``"gate"`` (module docstring).
        scale: α of the residual (``"residual"``, default 0.2), or the gate's reach in decades
            of the threshold (``"gate"``, default 1).
        base: the residual's QP, ``"qp"`` (default), ``"qp_observer"`` or ``"qp_aware"``; the
            gate's, ``"qp_event"``.
        workers: worker processes beside this one. The copies are split into ``workers + 1``
            shares (:func:`shares`): this process steps its share while each worker steps
            its own, in parallel (0: every copy in this process). The transitions are the
            same for any ``workers``.
        seed: copy c's first reset uses ``seed + c`` (also settable with ``vec.seed``).
        action_penalty: c ≥ 0; every arm's reward less c·mean(a²) of its action (the training
            reward's price on acting; the env's own reward is unchanged).
        critic_state: append to every arm's observation its copy's team state, the mean and the
            maximum over the copy's live arms of every observation feature (width 3× the arm's;
            for a centralised critic: MAPPO). A dead sub-env's row stays zeros.
        space: where a residual acts, ``"joint"`` or ``"null"`` (the tool Jacobian's null space;
            :class:`~coop_marl.learning.wrappers.ResidualAdapter`).
        send: the action's send entry (modes ``"residual"`` and ``"scratch"``; module docstring).
        engine: how the copies are stepped: ``"system"``, as one system over every copy's arms
            (:class:`~coop_marl.engine.VectorSystem`: each compiled pass once per vector step; modes
            ``"residual"`` on ``qp`` or ``qp_observer`` and ``"scratch"``, with or without
            ``send``), ``"copies"``, each copy as its own env, or ``"auto"`` (the default): the
            system where it serves the mode and scenarios, else the copies. The transitions are
            the same bit for bit.
    """
    check_seed(seed, "vector_env")  # before any worker starts
    items = list(scenario) if isinstance(scenario, (list, tuple)) else [scenario]
    loaded = [(parse_split(s).with_overrides(**overrides) if overrides else parse_split(s)) if is_split(s) else load_scenario(s, **overrides)
              for s in items]
    vec = ArmsVecEnv(loaded, num_envs, mode, scale, base, workers, action_penalty, critic_state, space, send, engine)
    if seed is not None:
        vec.seed(seed)
    return vec

