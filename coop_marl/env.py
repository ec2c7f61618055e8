"""The PettingZoo ``ParallelEnv`` over one PyBullet world of N arms (``docs/environment.md``).

A thin adapter over :class:`~coop_marl.system.ArmSystem` (the arms, their world, graph, events,
channel and reference, by index): it maps agent names to arm indices, checks actions, and builds
the dicts of a PettingZoo step. The kinematic state is computed once per step (a
:class:`~coop_marl.views.records.Snapshot`) and shared by observations, rewards, infos and
:meth:`CoopArmsEnv.local_view`.
"""

from __future__ import annotations

import copy
from typing import Any, NamedTuple

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .comm.protocol import Protocol, Requested
from .errors import ActionError, PolicyError, ScenarioError, SeedError, WorldError
from .sim.world import display_available
from .system import TOL, ArmSystem
from .task.scenario import Scenario, load_scenario, override_keys, unknown_override
from .views import observation
from .views.actions import AgentRows, check_dict, check_rows, check_send
from .views.episodes import EpisodeBook
from .views.records import EnvState, LocalView
from .views.step import StepRecord

__all__ = ["CentralizedEnv", "CoopArmsEnv", "StepRows", "parallel_env"]

#: "human" (PyBullet's GUI) only where a display exists: checkers that try every offered mode
#: (gymnasium's check_env) must pass headless.
RENDER_MODES = ["rgb_array", "human"] if display_available() else ["rgb_array"]

#: what an action holds: joint velocities, or joint velocities and a send decision (``docs/network.md``)
ACTION_MODES = ("velocity", "send")


def check_seed(seed, where: str) -> None:
    """Refuse a seed that numpy's seeding would not take (negative, not a whole number), naming it."""
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SeedError(f"{where}: seed = {seed!r}; expected None or a whole number >= 0 (numpy's seeding takes no "
                            "other): pass a seed >= 0")


class StepRows(NamedTuple):
    """One step of :meth:`CoopArmsEnv.step_rows`: what :meth:`~CoopArmsEnv.step`'s dicts hold, as
    arrays by arm index (N = every possible arm; rows of arms outside the system are there too
    and mean nothing)."""

    agents: list[str]  # the agents the step reports: the live ones before it, then any that joined
    arms: np.ndarray  # their arm indices, in that order
    observations: np.ndarray  # (N, obs_dim) float32
    rewards: np.ndarray  # (N,)
    terminated: np.ndarray  # (N,) bool
    truncated: bool  # the time limit: every reported agent's
    infos: dict[str, dict[str, Any]]  # every possible agent's info (arms outside the system too), each a fresh dict


def _of_system(name: str, doc: str) -> property:
    """A read-only attribute of the env that is its :class:`ArmSystem`'s ``name``."""
    return property(lambda self: getattr(self.system, name), doc=doc)


class CoopArmsEnv(ParallelEnv):
    """N redundant arms cooperating on a formation task; one agent per arm.

    Build it with :func:`coop_marl.parallel_env`. Agents are ``"arm_0" … "arm_{N-1}"``;
    actions are joint velocities [rad/s] inside the robot's limits; observations are flat
    ``float32`` vectors whose layout is :attr:`obs_layout`.

    Out-of-range actions are clipped to the velocity box and reported as
    ``velocity_limit_violation`` in ``info``; in kinematic mode a joint that would pass its
    angle limit stops at it and reports ``joint_limit_violation``. Actions for agents that are
    no longer in :attr:`agents` are ignored (PettingZoo convention).

    ``action_mode="send"`` (``docs/network.md``): every action gets one more entry in [−1, 1],
    the decision to send this step's message (sent when > 0; the channel's rate limit still
    applies), and every observation the ages of the neighbours' latest messages
    (``neighbor_age``) and the steps since the arm's own (``since_sent``): a policy that learns
    when to talk. The default ``"velocity"`` sends every step.
    """

    metadata = {"name": "coop_marl_v0", "render_modes": RENDER_MODES, "is_parallelizable": True}

    def __init__(self, scenario: Scenario, render_mode: str | None = None, action_mode: str = "velocity"):
        if action_mode not in ACTION_MODES:
            raise ScenarioError(f"action_mode = {action_mode!r} is not supported; expected one of {list(ACTION_MODES)}")
        if render_mode not in (None, "human", "rgb_array"):
            raise ScenarioError(
                f"render_mode = {render_mode!r} is not supported; expected None, 'human' or 'rgb_array'"
            )
        if render_mode == "human" and not display_available():
            raise WorldError(
                "render_mode = 'human' opens PyBullet's GUI, but this machine has no display (DISPLAY is not set); "
                "use render_mode='rgb_array' (frames as arrays, headless) or run under a display (e.g. xvfb-run)"
            )
        self.scenario = scenario
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / scenario.dt)}
        #: the arms by index: world, graph, events, channel, reference (this class names them)
        self.action_mode = action_mode
        self._send = action_mode == "send"
        self.system = sys_ = ArmSystem(scenario, gui=render_mode == "human", send=action_mode == "send")
        n, m = scenario.num_arms, sys_.robot.dof
        self.possible_agents = [f"arm_{i}" for i in range(n)]
        self._rows_of = AgentRows(self.possible_agents)  # the agents by row, for the action checks
        self.agent_index = self._rows_of.index
        self._set_agents([])
        #: who is in the episode (a batch of one copy)
        self._book = EpisodeBook([n], [scenario.max_cycles], [scenario.terminate_on_collision])
        self._none_ended = np.zeros(n, dtype=bool)  # a step's ``terminated`` when nothing can end it (shared, read-only)
        self._none_ended.flags.writeable = False
        vmax = sys_.vmax.astype(np.float32)
        if action_mode == "send":
            vmax = np.append(vmax, np.float32(1.0))
            self.use_protocol(Protocol(send=Requested()))
        # one space built, a shallow copy per agent (its own RNG): a Box's construction formats its bounds,
        # 3 ms for this observation's, which 10,000 arms would pay 20,000 times
        act = spaces.Box(-vmax, vmax, dtype=np.float32)
        self._action_spaces = {a: copy.copy(act) for a in self.possible_agents}
        box = spaces.Box(*observation.bounds(sys_.obs_layout, sys_.obs_dim), dtype=np.float32)
        self._obs_spaces = {a: copy.copy(box) for a in self.possible_agents}
        state_dim = n * (2 * m + 6) + 6 + 3 * len(scenario.obstacles)
        self.state_space = spaces.Box(-np.inf, np.inf, (state_dim,), dtype=np.float32)
        self.np_random, _ = seeding.np_random(None)
        self._annotations: dict[str, dict[str, Any]] = {}
        self._fired: tuple[str, ...] = ()
        self._load_of, self._load_lists = None, ()
        self._rows = np.zeros((0, sys_.obs_dim), dtype=np.float32)

    # --- the system's parts, by their names of before the split ------------------------------
    robot = _of_system("robot", "the robot model of every arm")
    topology = _of_system("topology", "the communication graph (:class:`~coop_marl.task.topology.Topology`)")
    bases = _of_system("bases", "(N, 4, 4) root-link poses [m]")
    offsets = _of_system("offsets", "(N, 3) formation offsets r_i^rp [m]")
    reference = _of_system("reference", "r_d(t), ṙ_d(t) [m], [m/s]")
    schedule = _of_system("schedule", "the scenario's events and the communication state")
    world = _of_system("world", "the PyBullet world")
    channel = _of_system("channel", "the message channel")
    comm = _of_system("comm", "the neighbour tables in force")
    rho = _of_system("rho", "ρ_i of every arm in force")
    num_slots = _of_system("num_slots", "neighbour slots of every observation")
    obs_layout = _of_system("obs_layout", "name → slice of the flat observation")
    obs_dim = _of_system("obs_dim", "the observation's width")

    @property
    def max_cycles(self) -> int:
        """The episode's time limit [steps] (the scenario's ``max_cycles``; settable)."""
        return int(self._book.max_cycles[0])

    @max_cycles.setter
    def max_cycles(self, steps: int) -> None:
        self._book.rules([steps], [self.scenario.terminate_on_collision])

    # --- spaces -------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    @property
    def fired_events(self) -> tuple[str, ...]:
        """What the scheduled events of the last step did, in words (``"arm_5 leaves"``); kept
        out of ``info`` so that infos stay numeric."""
        return self._fired

    @property
    def live_arms(self) -> np.ndarray:
        """The arm indices of :attr:`agents`, in their order (read-only)."""
        return self._live_index

    def current_neighbors(self, i: int) -> tuple[int, ...]:
        """Arm i's neighbours now (the topology's, less dropped links and absent arms)."""
        return self.system.comm.neighbors[i]

    @property
    def current_adjacency(self) -> np.ndarray:
        """The weight matrix A in force now (N×N; see :meth:`EventSchedule.adjacency`)."""
        return self.system.comm.A

    # --- episode --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """``options`` are taken and not read, as PettingZoo's API test expects of an env (it
        passes some): an episode starts from the seed and the scenario's fields (``q_noise``)."""
        check_seed(seed, "reset")
        if seed is not None:
            self.np_random, _ = seeding.np_random(int(seed))
        self._annotations, self._fired = {}, ()
        snap = self.system.reset(self.np_random)
        n = self.scenario.num_arms
        self._book.start(0, self.schedule.active)
        self._set_agents([a for a, on in zip(self.possible_agents, self.schedule.active) if on])
        flags = np.zeros(n, dtype=bool)
        self._rows = self.system.observations()
        obs = dict(zip(self.possible_agents, self._rows))
        infos = self._infos(flags, flags, snap.min_distance <= 0.0)
        if len(self.agents) < n:  # arms absent from the start have no agent yet
            obs, infos = {a: obs[a] for a in self.agents}, {a: infos[a] for a in self.agents}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        self.check_steppable()
        if self._send:
            u, vel_violation, self.system.channel.requested = check_send(actions, self._rows_of, self.system.vmax, TOL)
        else:
            u, vel_violation = check_dict(actions, self._rows_of, self.system.vmax, TOL)
        r = self._advance(u, vel_violation)
        agents, index, every = r.agents, self.agent_index, self.possible_agents
        whole = len(agents) == len(every)  # the common case: every arm reports, in order
        obs = dict(zip(every, r.observations)) if whole else {a: r.observations[index[a]] for a in agents}
        rewards = dict(zip(every, r.rewards.tolist())) if whole else {a: float(r.rewards[index[a]]) for a in agents}
        if r.terminated is self._none_ended:
            terminated = dict.fromkeys(agents, False)
        else:
            terminated = {a: bool(r.terminated[index[a]]) for a in agents}
        truncated = dict.fromkeys(agents, r.truncated)
        infos = r.infos if whole else {a: r.infos[a] for a in agents}
        return obs, rewards, terminated, truncated, infos

    def step_rows(self, actions) -> StepRows:
        """:meth:`step` with arrays instead of dicts, for loops that step many envs (the vector
        env): ``actions`` (len(agents), m) [rad/s], row k for ``agents[k]``; the same checks,
        clipping and step as :meth:`step` (``action_mode="velocity"`` only). Returns the step's
        :class:`StepRows`."""
        self.check_steppable()
        if self._send:
            raise ActionError("step_rows() takes joint velocities only; with action_mode='send' use step() (each action "
                              "holds a send decision)")
        u, vel_violation = check_rows(actions, self._rows_of, self.system.vmax, TOL)
        return self._advance(u, vel_violation)

    def check_steppable(self) -> None:
        if self.system.world.closed:  # (before the actions are looked at: none would help)
            raise WorldError("step() on a closed env; create a new env (close() frees the PyBullet client)")
        if self.system.snapshot is None:
            raise ActionError("step() before reset(); call env.reset(seed=...) first")
        if not self.agents:
            raise ActionError("every agent is done; call env.reset() to start a new episode")

    def _advance(self, u: np.ndarray, vel_violation: np.ndarray) -> StepRows:
        """Step the system with the checked commands ``u`` (N, m) and give the step as arrays
        (the agents that end here leave :attr:`agents`; :class:`~coop_marl.views.episodes.EpisodeBook`)."""
        u, joint_violation, fired = self.system.advance(u, self.np_random)
        self._fired = tuple(ev.describe() for ev in fired) if fired else ()
        collision = self.system.snapshot.min_distance <= 0.0
        rewards = self.system.rewards(u, joint_violation, vel_violation, self._live)
        out = self._book.step(self.system.steps, [fired], collision)
        joined = [self.possible_agents[k] for k in out.joined]
        agents = self.agents + joined if joined else self.agents
        arms = self._live_index if not joined else np.array([self.agent_index[a] for a in agents], dtype=np.int64)
        terminated = self._none_ended if out.terminated is None else out.terminated
        self._rows = self.system.observations()
        infos = self._infos(joint_violation, vel_violation, collision)
        if self._annotations:
            for a, extra in self._annotations.items():
                infos[a].update(extra)
            self._annotations = {}
        if out.out_of_time[0]:
            self._set_agents([])
        elif out.terminated is not None or joined:
            live = self._book.live
            self._set_agents([a for a, k in zip(agents, arms.tolist()) if live[k]])
        return StepRows(agents, arms, self._rows, rewards, terminated, bool(out.out_of_time[0]), infos)

    def _set_agents(self, agents: list[str]) -> None:
        self.agents = agents
        self._rows_of.set_live(agents)
        self._live_index, self._live = self._rows_of.live_index, self._rows_of.mask

    @property
    def observation_rows(self) -> np.ndarray:
        """(N, obs_dim) float32: every arm's observation of the last reset or step as one array,
        row i for arm i (the rows the observation dicts hand out; arms outside the system too)."""
        return self._rows

    def _infos(self, joint_violation, vel_violation, collision) -> dict[str, dict[str, Any]]:
        """Every possible agent's info of this step (arms outside the system too)."""
        snap = self.system.snapshot
        load = self._load_lists if snap.link_messages is self._load_of else self._load(snap)
        record = StepRecord.of(snap, self.scenario.gains.d_safe, joint_violation, vel_violation, collision)
        return record.infos(self.possible_agents, load)

    def _load(self, snap) -> tuple[list, list, list]:
        """The load columns of ``infos`` (messages, link copies, bytes); the ideal channel's stay
        the same while the neighbour tables do, so they are kept."""
        sent = snap.sent.astype(np.int64)
        load = (sent.tolist(), snap.link_messages.tolist(), (snap.link_messages * snap.message_bytes).tolist())
        if snap.row_ages is None and sent.all():
            self._load_of, self._load_lists = snap.link_messages, load
        return load

    # --- structured access --------------------------------------------------------------------
    def local_view(self, agent: str, *, centralised: bool = False) -> LocalView:
        """The structured local information of ``agent`` (what a controller may know).

        ``centralised=True`` is the all-to-all baseline's view (``qp_central``): every other
        arm's δ_j and the reference, as if the graph were complete and every arm informed.
        """
        if self.system.snapshot is None:
            raise ActionError("local_view() before reset(); call env.reset(seed=...) first")
        if agent not in self.agent_index:
            raise ActionError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self.system.local_view(self.agent_index[agent], self.possible_agents, centralised)

    def save_state(self) -> EnvState:
        """A token of the whole episode state: PyBullet's, and the env's own (time, event
        schedule, message buffers, RNG, agents). :meth:`restore_state` continues from it bit
        for bit. Tokens live as long as this env (PyBullet keeps its part in memory)."""
        if self.system.snapshot is None:
            raise ActionError("save_state() before reset(); call env.reset(seed=...) first")
        return self.system.save(self.np_random, agents=tuple(self.agents), fired=self._fired,
                                annotations=copy.deepcopy(self._annotations))

    def restore_state(self, token: EnvState) -> None:
        """Return to the state saved by :meth:`save_state`."""
        if not isinstance(token, EnvState):
            raise ActionError(f"restore_state() takes a token from save_state(); got {type(token).__name__}")
        self.system.restore(token, self.np_random)
        self._fired = token.fired
        self._annotations = copy.deepcopy(token.annotations)
        self._set_agents(list(token.agents))

    def set_arm_state(self, agent: str, q, dq=None) -> None:
        """Overwrite one arm's joint angles [rad] (and velocities [rad/s], default 0) in place.

        The observations, infos and local views are recomputed at once; time does not advance.
        """
        if self.system.snapshot is None:
            raise ActionError("set_arm_state() before reset(); call env.reset(seed=...) first")
        self.system.set_arm_state(self.agent_index[agent], q, 0.0 if dq is None else dq, self.np_random)

    @property
    def protocol(self) -> Protocol:
        """The arms' communication protocol in force (:class:`~coop_marl.comm.channel.Protocol`)."""
        return self.system.channel.protocol

    def use_protocol(self, protocol: Protocol) -> None:
        """Run the arms' communication with ``protocol`` from the next message on: when they send
        and how their observer reads message ages (``docs/network.md``). A policy that needs
        one installs it when it is built (``qp_aware``, ``qp_event``; ``zero`` and ``random``
        send nothing)."""
        if not isinstance(protocol, Protocol):
            raise PolicyError(f"use_protocol() takes a coop_marl.comm.Protocol; got {type(protocol).__name__}")
        self.system.channel.protocol = protocol

    def annotate(self, agent: str, info: dict[str, Any]) -> None:
        """Add entries to ``agent``'s info of the next ``step`` (how a policy reports, e.g. QP status)."""
        self._annotations.setdefault(agent, {}).update(info)

    def annotate_each(self, agents: list[str], infos: list[dict[str, Any]]) -> None:
        """:meth:`annotate` of ``infos[k]`` to ``agents[k]``, for a policy that reports on every
        arm of a step (the env may keep the dicts it is handed: give fresh ones)."""
        mine = self._annotations
        for a, extra in zip(agents, infos):
            found = mine.get(a)
            if found is None:
                mine[a] = extra
            else:
                found.update(extra)

    def state(self) -> np.ndarray:
        """Global state: every arm's q, dq, tool point and δ, then r_d, ṙ_d and obstacle centres."""
        if self.system.snapshot is None:
            raise ActionError("state() before reset(); call env.reset(seed=...) first")
        return self.system.state()

    # --- rendering and lifetime ------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode; pass render_mode='rgb_array' to the env")
            return None
        return self.system.render(frame=self.render_mode == "rgb_array")

    def close(self) -> None:
        """Free the PyBullet client. Safe to call more than once."""
        self.system.close()

    # A PyBullet client cannot travel between processes: a pickled env carries its scenario
    # and rebuilds a fresh world when unpickled (call reset() before use).
    def __getstate__(self) -> dict:
        return {"scenario": self.scenario, "render_mode": self.render_mode, "action_mode": self.action_mode}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["scenario"], state["render_mode"], state.get("action_mode", "velocity"))


def parallel_env(scenario: str | Scenario = "ring4", render_mode: str | None = None, action_mode: str = "velocity",
                 **overrides: Any) -> CoopArmsEnv:
    """A :class:`CoopArmsEnv` of a bundled scenario name, a TOML path or a Scenario.

    ``action_mode``: ``"velocity"`` (joint velocities) or ``"send"`` (and a send decision; see
    :class:`CoopArmsEnv`). Keyword arguments override scenario fields (``num_arms=6``,
    ``topology="star"``, ``c0=2.0``, ``reference="static"``, ``channel={"loss": 0.3}`` …);
    see :meth:`Scenario.with_overrides`.
    """
    for key in overrides:  # a misspelt argument of this function's is named as one
        if key not in override_keys():
            raise ScenarioError(unknown_override(key, also=("scenario", "render_mode", "action_mode")))
    return CoopArmsEnv(load_scenario(scenario, **overrides), render_mode=render_mode, action_mode=action_mode)


class CentralizedEnv(gymnasium.Env):
    """Single-agent Gymnasium form: all arms' observations and actions concatenated.

    The reward is the team mean; the episode terminates when every arm has terminated and is
    truncated at ``max_cycles``.
    """

    metadata = {"render_modes": RENDER_MODES}

    def __init__(self, scenario: str | Scenario = "ring4", render_mode: str | None = None, **overrides: Any):
        self.par = parallel_env(scenario, render_mode=render_mode, **overrides)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.par.metadata["render_fps"]}
        agents = self.par.possible_agents
        obs = [self.par.observation_space(a) for a in agents]
        act = [self.par.action_space(a) for a in agents]
        self.observation_space = spaces.Box(
            np.concatenate([o.low for o in obs]), np.concatenate([o.high for o in obs]), dtype=np.float32
        )
        self.action_space = spaces.Box(
            np.concatenate([a.low for a in act]), np.concatenate([a.high for a in act]), dtype=np.float32
        )
        self._m = self.par.robot.dof
        self._last_obs: dict[str, np.ndarray] = {}

    def _flat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self._last_obs.update(obs)
        return np.concatenate([self._last_obs[a] for a in self.par.possible_agents])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_seed(seed, "reset")
        seed = None if seed is None else int(seed)  # gymnasium takes a Python int only
        super().reset(seed=seed)
        obs, infos = self.par.reset(seed=seed, options=options)
        self._last_obs = {}
        return self._flat(obs), {"agents": infos}

    def step(self, action):
        action = np.asarray(action, dtype=float)
        if action.shape != self.action_space.shape:
            raise ActionError(f"action has shape {action.shape}; expected {self.action_space.shape}")
        per = action.reshape(len(self.par.possible_agents), self._m)
        actions = {a: per[self.par.agent_index[a]] for a in self.par.agents}
        obs, rewards, terminated, truncated, infos = self.par.step(actions)
        # ``par.step`` refuses a step without live agents, so every dict here has one entry at least
        reward = float(np.mean(list(rewards.values())))
        done = all(terminated.values())
        trunc = any(truncated.values()) and not done
        return self._flat(obs), reward, done, trunc, {"agents": infos}

    def render(self):
        return self.par.render()

    def close(self):
        self.par.close()
