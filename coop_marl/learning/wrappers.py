"""PettingZoo ``ParallelEnv`` → ``ParallelEnv`` wrappers.

* :class:`ResidualWrapper` — residual RL on the QP: u = Π(u_qp + α·a⊙θ̇_max);
* :class:`SafetyWrapper` — u = Π(a) for policies that act directly;
* :func:`black_death` — SuperSuit's ``black_death`` for vectorised training, as released in
  SuperSuit ≤ 3.11 with two gaps closed: an episode ends when every live agent is terminated
  *or* truncated (the release tests *and*, so a truncated episode never ends: SuperSuit issue
  #254, fixed upstream by PR #265), and agents absent at reset (arms that join later) get
  zero observations from the start, not only after they leave;
* :class:`AllArms` — the same idea without SuperSuit, for clients that need every possible
  agent in every step with the same info keys (TorchRL's ``PettingZooWrapper``, BenchMARL).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from ..comm.protocol import EventTriggered, Requested, Silent
from ..control.batch import residual_commands
from ..control.policy import ZeroPolicy, make_base
from ..control.projection import Projection, ProjectionResult
from ..control.solver import DEFAULT_SOLVER
from ..env import StepRows
from ..errors import ActionError, PolicyError
from ..sim.kernels import compiled

__all__ = ["AllArms", "GateAdapter", "GateWrapper", "ResidualAdapter", "ResidualWrapper", "SafetyWrapper", "black_death"]


@compiled
def append_columns(obs, extra, scale, out):
    """out ← [obs | extra / scale] row by row (float32 out: an observation with u_base/θ̇_max appended)."""
    n, d = obs.shape
    m = extra.shape[1]
    for r in range(n):
        for k in range(d):
            out[r, k] = obs[r, k]
        for k in range(m):
            out[r, d + k] = extra[r, k] / scale[k]


def black_death(env):
    """Zero observations and rewards for arms not in the system, so every step has all agents.

    Use it before ``supersuit.pettingzoo_env_to_vec_env_v1`` for scenarios where arms leave
    or join (``faults8``). Requires ``supersuit`` (the ``rl`` extra).
    """
    from supersuit.multiagent_wrappers.black_death import black_death_par

    class _BlackDeath(black_death_par):
        def reset(self, seed=None, options=None):
            obs, infos = self.env.reset(seed=seed, options=options)
            self.agents = list(self.env.possible_agents)
            self._check_valid_for_black_death()
            pad = {a: np.zeros_like(self.observation_space(a).low) for a in self.agents if a not in obs}
            return {**obs, **pad}, {**{a: {} for a in pad}, **infos}

        def step(self, actions):
            live = {a: actions[a] for a in self.env.agents}
            obs, rewards, terms, truncs, infos = self.env.step(live)
            missing = [a for a in self.agents if a not in obs]
            done = bool(terms) and all(terms[a] or truncs[a] for a in terms)
            out_obs = {**{a: np.zeros_like(self.observation_space(a).low) for a in missing}, **obs}
            out_rew = {**{a: 0.0 for a in missing}, **rewards}
            out_info = {**{a: {} for a in missing}, **infos}
            dones = dict.fromkeys(self.agents, done)
            if done:
                self.agents = []
            return out_obs, out_rew, dones, dones, out_info

    return _BlackDeath(env)


def absent_value(key: str, value):
    """What :class:`AllArms` reports under ``key`` for an arm outside the system, given a present
    arm's ``value``: no number a real arm reports. Real numbers NaN, integer codes (``qp_status``,
    ``projection_status``) −1, flags False."""
    v = np.asarray(value)
    if v.dtype == bool:
        return np.zeros_like(v)
    if v.dtype.kind in "iu":
        return np.full_like(v, -1)
    return np.full_like(v, np.nan, dtype=float)


class AllArms(BaseParallelWrapper):
    """Every possible agent in every step, for clients that fix their agents and info keys at
    reset (TorchRL's ``PettingZooWrapper``, hence BenchMARL).

    An arm outside the system (it left, or joins later) has a zero observation, zero reward and
    infos that cannot pass for a present arm's (:func:`absent_value`: real numbers NaN, status
    codes −1); ``info["active"]`` is 1 for an arm in the system, 0 otherwise. Every number is finite
    for an arm in the system: ``min_obstacle_distance``, ∞ in the env when nothing is within the
    influence distance, is that distance here (the scenario's ``gains.d_influence``: a reading of
    exactly it means nothing nearer; closer readings are exact), so logs never average an ∞.
    An arm that left is ``terminated`` from its leaving step on (so a learner does not bootstrap
    through its dead stretch); one that has not joined yet is not. The episode ends for all arms
    together, when it ends for the live ones. TorchRL ends a parallel env's episode when *any*
    agent is done unless told otherwise, so pass ``done_on_any=False``::

        PettingZooWrapper(env=AllArms(coop_marl.parallel_env("faults8")), done_on_any=False,
                          categorical_actions=False)

    A terminated agent that stays in ``agents`` breaks PettingZoo's own rule (a done agent
    leaves), which is the point for fixed-agent clients; ``terminate_departed=False`` keeps a
    departed arm's ``terminated`` False instead (its ``active`` 0 still says it is gone), for
    PettingZoo's API checker.
    """

    def __init__(self, env, terminate_departed: bool = True):
        super().__init__(env)
        self.terminate_departed = terminate_departed

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.possible_agents)
        first = next(iter(infos.values()))
        self._blank = {k: absent_value(k, v) for k, v in first.items()}
        self._far = float(self.env.unwrapped.scenario.gains.d_influence)
        self._gone: set[str] = set()
        return self._fill(obs, infos)

    def _fill(self, obs, infos):
        out_obs, out_info = {}, {}
        for a in self.agents:
            if a in obs:
                info = {**{k: infos[a].get(k, z) for k, z in self._blank.items()}, "active": 1.0}
                if "min_obstacle_distance" in info:  # ∞ (nothing within the influence distance) → that distance
                    info["min_obstacle_distance"] = min(info["min_obstacle_distance"], self._far)
                out_obs[a], out_info[a] = obs[a], info
            else:
                out_obs[a] = np.zeros(self.observation_space(a).shape, dtype=self.observation_space(a).dtype)
                out_info[a] = {**self._blank, "active": 0.0}
        return out_obs, out_info

    def step(self, actions):
        obs, rewards, terms, truncs, infos = self.env.step({a: actions[a] for a in self.env.agents})
        out_obs, out_info = self._fill(obs, infos)
        done = not self.env.agents
        if self.terminate_departed:
            self._gone |= {a for a, t in terms.items() if t and not done}  # left the system
        ended = done and any(terms.values()) and all(terms.values())
        term = {a: ended or a in self._gone for a in self.agents}
        trunc = {a: done and not term[a] for a in self.agents}
        out_rew = {a: float(rewards.get(a, 0.0)) for a in self.agents}
        if done:
            self.agents = []
        return out_obs, out_rew, term, trunc, out_info


class SafetyWrapper(BaseParallelWrapper):
    """u = Π(a): every agent's joint-velocity action is projected through the QP's obstacle
    rows and joint box before it reaches the env. ``info[agent]`` gains
    ``projection_correction`` (‖Π(a) − a‖ [rad/s]) and ``projection_status``.

    Args:
        env: a coop_marl ParallelEnv (or a wrapper of one).
        solver: QP backend of the projection (default: the default solver).
        **gains: overrides of the scenario's gains (κ1, ε, κ2, d_s, d_influence).
    """

    def __init__(self, env, solver: str | None = None, **gains):
        super().__init__(env)
        base = env.unwrapped
        self.projection = Projection(dataclasses.replace(base.scenario.gains, **gains), solver or DEFAULT_SOLVER)

    def step_rows(self, actions) -> StepRows:
        """:meth:`step` with arrays (:meth:`CoopArmsEnv.step_rows`): ``actions`` (len(agents), m),
        row k for ``agents[k]``."""
        base = self.env.unwrapped
        base.check_steppable()
        agents = base.agents
        m = base.robot.dof
        _one_row_each(agents, actions)
        rows = [_finite_action(agent, a) for agent, a in zip(agents, actions)]
        for agent, row in zip(agents, rows):
            if row.shape != (m,):
                raise ActionError(f"action of {agent} has shape {row.shape}; expected ({m},) joint velocities [rad/s]")
        return base.step_rows(np.array([result.u for result in self._project(agents, rows)]))

    def step(self, actions):
        live = set(self.env.unwrapped.agents)
        agents = [a for a in actions if a in live]
        rows = [_finite_action(agent, actions[agent]) for agent in agents]
        return self.env.step({agent: result.u for agent, result in zip(agents, self._project(agents, rows))})

    def _project(self, agents: list[str], rows: list[np.ndarray]) -> list[ProjectionResult]:
        """Π of each agent's row, annotated on the env: every arm in one pass when every row has
        the arm's shape, else one arm at a time (the env then names the agent whose action has
        the wrong shape)."""
        base = self.env.unwrapped
        m = base.robot.dof
        if all(r.shape == (m,) for r in rows):
            results = self.projection.project(self.env, agents, np.array(rows).reshape(len(rows), m))
        else:
            results = [self.projection(base.local_view(a), r) for a, r in zip(agents, rows)]
        base.annotate_each(agents, [result.info() for result in results])
        return results


class ResidualAdapter:
    """The residual map shared by :class:`ResidualWrapper` (training) and learned policies
    (evaluation): a ∈ [−1, 1]^m ↦ u = Π(u_base + α · a ⊙ θ̇_max).

    The observation is extended with u_base / θ̇_max (``m`` entries, in [−1, 1]), named
    ``"base_command"`` in :attr:`obs_layout`.

    ``space="null"``: the residual moves only in the null space of the arm's tool-position
    Jacobian J (the one its QP uses, from its own measured joints), u = Π(u_base + N r) with
    r = α · a ⊙ θ̇_max and N = I − Jᵀ(JJᵀ)⁻¹J: J N r = 0, so to first order in the step the
    residual cannot move the tool away from where the QP sends it; it can only use the
    redundancy (manipulability, clearance). ``"joint"`` (the default) adds r as it is.
    """

    SPACES = ("joint", "null")

    def __init__(self, env, base: str = "qp", scale: float = 0.2, solver: str | None = None, space: str = "joint",
                 send: bool = False, **base_kwargs):
        if env.unwrapped.action_mode == "send":
            what = ("the learned send gate decides sending itself, by its threshold" if isinstance(self, GateAdapter)
                    else "a residual with send=True decides sending itself" if send
                    else "a residual acts on the joint velocities alone")
            raise PolicyError(f"env action_mode = 'send' (each action carries its send decision), but {what}: make the "
                              f"env with action_mode='velocity' (the default: coop_marl.parallel_env(name)) and give "
                              f"that env to the policy")
        if not 0.0 < scale <= 2.0:
            raise PolicyError(f"residual scale α = {scale} must be in (0, 2]")
        if space not in self.SPACES:
            raise PolicyError(f"residual space = {space!r}; expected one of {list(self.SPACES)} (the joint space, or the "
                              "tool Jacobian's null space)")
        if space == "null" and base == "zero":
            raise PolicyError("residual space 'null' on base 'zero' could never move the tool; a policy from scratch acts "
                              "in the joint space")
        self.env, self.scale, self.space = env, float(scale), space
        raw = env.unwrapped
        before = raw.protocol
        self.base = make_base(base, env, **({"solver": solver} if solver else {}), **base_kwargs)
        if isinstance(raw.protocol.send, Silent):  # a learned policy reads its neighbours' messages: a base that
            raw.use_protocol(before)                # sends nothing (zero, under a policy from scratch) must not silence them
        self.projection = Projection(raw.scenario.gains, solver or DEFAULT_SOLVER)
        self.vmax = raw.robot.velocity_array
        m = raw.robot.dof
        self.obs_layout = {**raw.obs_layout, "base_command": slice(raw.obs_dim, raw.obs_dim + m)}
        inner = raw.observation_space(raw.possible_agents[0])
        low, high = [inner.low, -np.ones(m, np.float32)], [inner.high, np.ones(m, np.float32)]
        #: whether the action's last entry decides sending (> 0 sends) and the observation ends with
        #: what the send mode observes (``ArmSystem.talk_rows``)
        self.send = bool(send)
        if self.send:
            start, k = raw.obs_dim + m, raw.num_slots
            self.obs_layout |= {"neighbor_age": slice(start, start + k), "since_sent": slice(start + k, start + k + 1),
                                "message_drift": slice(start + k + 1, start + k + 2)}
            low.append(np.zeros(k + 2, np.float32))
            high.append(np.full(k + 2, np.inf, np.float32))
            self._talk_protocol(raw)
        self.observation_space = spaces.Box(np.concatenate(low), np.concatenate(high), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (m + self.send,), dtype=np.float32)
        self._rows: list[str] = []  # the agents of the last augment, in the order of _base_rows
        self._base_rows = np.zeros((0, m))
        #: the base's commands as rows for every arm at once (no dicts): the QP's compiled pass, or zeros
        rows_form = getattr(self.base, "batch", None) is not None or isinstance(self.base, ZeroPolicy)
        self._base_pass = self.base.command_rows if rows_form else None

    def _talk(self, raw) -> np.ndarray:
        """The send mode's columns of every arm (:meth:`~coop_marl.system.ArmSystem.talk_rows`)."""
        return raw.system.talk_rows()

    def _talk_protocol(self, raw) -> None:
        """Install the base's protocol with the arms' requests as its send rule."""
        raw.use_protocol(dataclasses.replace(raw.protocol, send=Requested()))

    def _sends(self, agents: list[str], actions):
        """With ``send``: write each agent's send decision (its action's last entry > 0) to the
        channel and return the actions without it; otherwise ``actions`` as they are."""
        if not self.send or not len(agents):
            return actions
        m = len(self.vmax)
        rows = [_finite_action(agent, x, m + 1) for agent, x in zip(agents, actions)]
        a = np.array(rows).reshape(len(agents), m + 1)
        raw = self.env.unwrapped
        index = raw.agent_index
        requested = np.zeros(len(raw.possible_agents), dtype=bool)
        requested[[index[x] for x in agents]] = a[:, m] > 0
        raw.system.channel.requested = requested
        return a[:, :m]

    @property
    def base_command(self) -> dict[str, np.ndarray]:
        """u_base of the agents of the last :meth:`augment` (zeros for agents the base did not command)."""
        return dict(zip(self._rows, self._base_rows))

    def reset(self, seed=None):
        self.base.reset(seed)
        self._rows, self._base_rows = [], np.zeros((0, len(self.vmax)))

    def augment(self, observations: dict) -> dict:
        """Compute u_base for the current state and append it to every observation (one
        array for all agents: per-agent numpy calls cost more than their arithmetic)."""
        agents = list(observations)
        raw = self.env.unwrapped
        index = raw.agent_index
        arms = raw.live_arms if agents == raw.agents else np.fromiter((index[a] for a in agents), dtype=np.int64, count=len(agents))
        rows_now = raw.observation_rows
        if agents == raw.possible_agents and all(getattr(observations[a], "base", None) is rows_now for a in agents):
            obs = rows_now  # the env's own array: every arm, in order (the dict's rows are its rows)
        elif agents:
            obs = np.array([observations[a] for a in agents])  # (np.stack is slower on these small rows)
        else:
            obs = np.zeros((0, raw.obs_dim), dtype=np.float32)
        return dict(zip(agents, self._augment(agents, arms, obs, observations)))

    def augment_rows(self, agents: list[str], arms: np.ndarray, out: np.ndarray) -> None:
        """:meth:`augment` without dicts: ``out[arms]`` ← the env's observation rows of ``arms``
        (the arm indices of ``agents``, the agents a step reports) with u_base appended."""
        raw = self.env.unwrapped
        if len(arms) == len(out) and agents == raw.possible_agents:  # every arm, in order: written in place
            self._augment(agents, arms, raw.observation_rows, None, out, whole=True)
        else:
            out[arms] = self._augment(agents, arms, raw.observation_rows[arms], None)

    def _augment(self, agents: list[str], arms: np.ndarray, obs: np.ndarray, observations: dict | None,
                 out: np.ndarray | None = None, whole: bool = False) -> np.ndarray:
        """[obs | u_base / θ̇_max] for ``agents`` (arm indices ``arms``, their observations ``obs``
        as rows; ``observations``: the same as a dict, when there is one), written to ``out``
        (a new array when None). ``whole``: ``agents`` are every possible agent, in order."""
        self._rows = agents
        raw = self.env.unwrapped
        if self._base_pass is not None:
            u, _ = self._base_pass()
            tail = u if whole else u[arms]  # (the pass's own new array: every arm's row)
        else:
            base = self.base(observations if observations is not None else dict(zip(agents, obs)))
            tail = np.zeros((len(agents), len(self.vmax)))
            for k, a in enumerate(agents):
                if a in base:
                    tail[k] = base[a]
        self._base_rows = tail
        width = self.observation_space.shape[0]
        rows = np.empty((len(agents), width), dtype=np.float32) if out is None else out
        if self.send:
            start = raw.obs_dim + len(self.vmax)
            append_columns(obs, tail, self.vmax, rows[:, :start])
            talk = self._talk(raw)
            rows[:, start:] = talk if whole else talk[arms]
        else:
            append_columns(obs, tail, self.vmax, rows)
        return rows

    def command(self, agent: str, action) -> ProjectionResult:
        return self.commands([agent], [action])[0]

    def commands(self, agents: list[str], actions) -> list[ProjectionResult]:
        """Π(u_base + α · clip(a, −1, 1) ⊙ θ̇_max) of each agent, ``actions`` in the same order."""
        if not len(agents):
            return []
        return self.projection.project(self.env, agents, self._desired(agents, self._sends(agents, actions)))

    def annotated_commands(self, agents: list[str], actions) -> np.ndarray:
        """:meth:`commands` as rows (len(agents), m), each agent's ``projection_correction`` and
        ``projection_status`` annotated on the env (no record per agent: the training step's form)."""
        if not len(agents):
            return np.zeros((0, len(self.vmax)))
        actions = self._sends(agents, actions)
        batch = self.projection.batch
        base = self.env.unwrapped
        if batch is not None and agents == self._rows and self.space == "joint":  # the training step: the map and Π in one call
            try:
                a = np.asarray(actions, dtype=float)
            except (TypeError, ValueError):
                a = None
            if a is not None and a.shape == self._base_rows.shape:
                arms = base.live_arms if agents == base.agents else np.fromiter(
                    (base.agent_index[x] for x in agents), dtype=np.int64, count=len(agents))
                done = batch.residual(base.system, arms, a, self._base_rows, self.scale, self.vmax)
                if done is not None:
                    u, _, correction, status = done
                    base.annotate_each(agents, [{"projection_correction": c, "projection_status": s}
                                                for c, s in zip(correction.tolist(), status.tolist())])
                    return u
        u_d = self._desired(agents, actions)  # (raises for a bad action, naming the agent)
        if batch is None:
            results = self.projection.project(self.env, agents, u_d)
            for agent, r in zip(agents, results):
                base.annotate(agent, r.info())
            return np.array([r.u for r in results]).reshape(u_d.shape)
        index = base.agent_index
        arms = np.fromiter((index[a] for a in agents), dtype=np.int64, count=len(agents))
        u, _, correction, status = batch(base.system, arms, u_d)
        for agent, c, s in zip(agents, correction.tolist(), status.tolist()):
            base.annotate(agent, {"projection_correction": c, "projection_status": s})
        return u

    def _desired(self, agents: list[str], actions) -> np.ndarray:
        """u_base + α · clip(a, −1, 1) ⊙ θ̇_max, rows in the order of ``agents`` (a bad action raises, naming its agent)."""
        m = len(self.vmax)
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            a = None
        if agents == self._rows:
            base = self._base_rows
        else:
            known = self.base_command
            base = np.array([known[agent] if agent in known else np.zeros(m) for agent in agents]).reshape(len(agents), m)
        u = np.empty((len(agents), m))
        if a is None or a.shape != (len(agents), m) or not residual_commands(a, base, self.scale, self.vmax, u):
            a = np.array([_finite_action(agent, x, m) for agent, x in zip(agents, actions)])  # raises, naming the agent
            residual_commands(a, base, self.scale, self.vmax, u)
        if self.space == "null" and len(agents):
            raw = self.env.unwrapped
            arms = [raw.agent_index[x] for x in agents]
            u = base + null_space(raw.system.snapshot.measured.jacobian[arms], u - base)
        return u


class ResidualWrapper(BaseParallelWrapper):
    """Residual RL on the QP: the action a ∈ [−1, 1]^m becomes u = Π(u_qp + α · a ⊙ θ̇_max).

    Observations are the env's with u_qp / θ̇_max appended (``obs_layout["base_command"]``);
    ``info[agent]`` gains ``projection_correction`` and ``projection_status``, and the QP's
    ``qp_status``. A zero action reproduces the QP's command exactly.
    """

    def __init__(self, env, base: str = "qp", scale: float = 0.2, solver: str | None = None, space: str = "joint",
                 send: bool = False, **base_kwargs):
        super().__init__(env)
        self._use(ResidualAdapter(env, base, scale, solver, space, send, **base_kwargs))

    def _use(self, adapter: ResidualAdapter) -> None:
        self.adapter = adapter
        self.obs_layout = adapter.obs_layout
        #: the shape of a step's augmented rows: every possible arm, the observation and u_base
        self.rows_shape = (len(self.env.unwrapped.possible_agents), adapter.observation_space.shape[0])

    def observation_space(self, agent):
        return self.adapter.observation_space

    def action_space(self, agent):
        return self.adapter.action_space

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.adapter.reset(seed)
        return self.adapter.augment(obs), infos

    def step(self, actions):
        base = self.env.unwrapped
        agents = base.agents
        for agent in agents:
            if agent not in actions:
                raise ActionError(f"no action for live agent {agent}; give every agent in env.agents an action")
        commands = dict(zip(agents, self.adapter.annotated_commands(agents, [actions[a] for a in agents]))) if agents else {}
        obs, rewards, terms, truncs, infos = self.env.step(commands)
        if base.agents:
            return self.adapter.augment(obs), rewards, terms, truncs, infos
        return {a: self._pad(o) for a, o in obs.items()}, rewards, terms, truncs, infos

    def step_rows(self, actions, out: np.ndarray | None = None) -> StepRows:
        """:meth:`step` with arrays (:meth:`CoopArmsEnv.step_rows`): ``actions`` (len(agents), m),
        row k for ``agents[k]``; the observations of the returned :class:`StepRows` are the
        augmented ones (N, obs_dim + m), rows by arm (those of arms the step does not report are
        zeros). ``out``: an (N, obs_dim + m) float32 array to write them to and return (the vector
        env's rows of this copy), else a new one."""
        base = self.env.unwrapped
        base.check_steppable()
        agents = base.agents
        _one_row_each(agents, actions)
        if out is None:
            out = np.zeros(self.rows_shape, dtype=np.float32)
        elif out.shape != self.rows_shape or out.dtype != np.float32:  # (before the step: the world unchanged)
            raise ValueError(f"step_rows out has shape {out.shape} and dtype {out.dtype}; expected {self.rows_shape} float32")
        r = base.step_rows(self.adapter.annotated_commands(agents, actions))
        if len(r.arms) != len(out):
            out[:] = 0.0  # (a new array is zeros already; the cost is one small fill)
        if base.agents:
            self.adapter.augment_rows(r.agents, r.arms, out)
        else:  # the episode is over: no base command, the observations padded
            out[r.arms, : base.obs_dim] = r.observations[r.arms]
            out[r.arms, base.obs_dim :] = 0.0
        return StepRows(r.agents, r.arms, out, r.rewards, r.terminated, r.truncated, r.infos)

    def _pad(self, o):
        return np.concatenate([o, np.zeros(self.rows_shape[1] - len(o), np.float32)])


class GateAdapter(ResidualAdapter):
    """A learned send gate on the event-triggered rule (``mode="gate"``, ``docs/network.md``):
    the arms move by the base's command as it is (``qp_event``: ``qp_aware``'s controller, its
    observer, prediction and relay) and each arm's action a ∈ [−1, 1] moves its own threshold,
    h_i = h(t) · 10^(−reach · a): a > 0 sends sooner, a < 0 later, a = 0 is the rule as written.
    The observation is the residual's with what the send mode observes (``neighbor_age``,
    ``since_sent``, ``message_drift``) and ``threshold_drift`` (the drift over the rule's threshold
    now, :meth:`_talk`). A residual on the send decision, as
    :class:`ResidualAdapter` is one on the command."""

    def __init__(self, env, base: str = "qp_event", reach: float = 1.0, solver: str | None = None, **base_kwargs):
        if not 0.0 < reach <= 2.0:
            raise PolicyError(f"send gate reach = {reach} must be in (0, 2] decades of the threshold")
        super().__init__(env, base, reach, solver, "joint", True, **base_kwargs)
        self.reach = float(reach)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        end = self.observation_space.shape[0]
        self.obs_layout["threshold_drift"] = slice(end, end + 1)
        low, high = self.observation_space.low, self.observation_space.high
        self.observation_space = spaces.Box(np.append(low, np.float32(0)), np.append(high, np.float32(np.inf)), dtype=np.float32)

    def _talk(self, raw) -> np.ndarray:
        """The send mode's columns and ``threshold_drift``, log10(1 + e / h(t)): the message's
        drift (the rule's horizon) over the rule's threshold now (1 where the rule as written sends)."""
        rule, sys_ = raw.protocol.send, raw.system
        e = sys_.drift(rule.horizon)
        extra = np.log10(1.0 + e / rule.limit(sys_.steps, sys_.scenario.dt))
        return np.concatenate([sys_.talk_rows(), extra[:, None].astype(np.float32)], axis=1)

    def _talk_protocol(self, raw) -> None:
        if not isinstance(raw.protocol.send, EventTriggered):
            raise ValueError(f"a send gate moves an event-triggered rule's threshold; its base sends by {raw.protocol.send.describe()!r}: "
                             "use base 'qp_event'")

    def _sends(self, agents: list[str], actions):
        """Each agent's threshold factor 10^(−reach · clip(a, −1, 1)) to the channel (1 for the others)."""
        raw = self.env.unwrapped
        gate = np.ones(len(raw.possible_agents))
        if len(agents):
            a = np.array([_finite_action(agent, x, 1) for agent, x in zip(agents, actions)]).reshape(len(agents))
            gate[[raw.agent_index[x] for x in agents]] = 10.0 ** (-self.reach * np.clip(a, -1.0, 1.0))
        raw.system.channel.gate = gate
        return None

    def _base_for(self, agents: list[str]) -> np.ndarray:
        if agents == self._rows:
            return self._base_rows
        known, m = self.base_command, len(self.vmax)
        return np.array([known[a] if a in known else np.zeros(m) for a in agents]).reshape(len(agents), m)

    def commands(self, agents: list[str], actions) -> list[ProjectionResult]:
        """The base's command of each agent, unchanged; the gate's thresholds to the channel."""
        if not len(agents):
            return []
        self._sends(agents, actions)
        return [ProjectionResult(u, False, 0.0, "unchanged") for u in self._base_for(agents)]

    def annotated_commands(self, agents: list[str], actions) -> np.ndarray:
        if not len(agents):
            return np.zeros((0, len(self.vmax)))
        self._sends(agents, actions)
        return self._base_for(agents)


class GateWrapper(ResidualWrapper):
    """The learned send gate of :class:`GateAdapter` as a ParallelEnv wrapper: the action is one
    entry per arm, its threshold's move in decades over ``reach``; the arms move by the base's
    command."""

    def __init__(self, env, base: str = "qp_event", reach: float = 1.0, solver: str | None = None, **base_kwargs):
        BaseParallelWrapper.__init__(self, env)
        self._use(GateAdapter(env, base, reach, solver, **base_kwargs))


def null_space(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """N r = r − Jᵀ (J Jᵀ)⁻¹ J r of every row: ``J`` (k, 3, m) the tool-position Jacobians, ``r``
    (k, m). A Jacobian of rank < 3 (a singular arm) takes the least-squares pseudo-inverse."""
    Jr = np.einsum("kij,kj->ki", J, r)
    JJt = np.einsum("kij,klj->kil", J, J)
    try:
        y = np.linalg.solve(JJt, Jr[..., None])[..., 0]
    except np.linalg.LinAlgError:
        y = np.einsum("kij,kj->ki", np.linalg.pinv(JJt), Jr)
    return r - np.einsum("kij,ki->kj", J, y)


def _one_row_each(agents: list[str], actions) -> None:
    """``actions`` has one row for each of ``agents`` (the form of ``step_rows``)."""
    try:
        count = len(actions)
    except TypeError:
        raise ActionError(f"actions must be one row per agent of env.agents ({len(agents)}); got {actions!r}") from None
    if count != len(agents):
        raise ActionError(f"{count} action rows for the {len(agents)} agents of env.agents; give one row to each, in that order")


def _finite_action(agent: str, a, m: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ActionError(f"action of {agent} is not a real number array: {a!r}") from None
    if m is not None and arr.shape != (m,):
        raise ActionError(f"action of {agent} has shape {arr.shape}; expected ({m},), one residual in [-1, 1] per joint")
    if not np.all(np.isfinite(arr)):
        raise ActionError(f"action of {agent} is not finite: {arr.tolist()}")
    return arr
