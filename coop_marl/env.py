"""The PettingZoo ``ParallelEnv`` over one PyBullet world of N arms (``docs/environment.md``).

A thin adapter: it maps agent names to arm indices and composes the robot spec, the world,
the task and the topology. The kinematic state is computed once per step (a
:class:`Snapshot`) and shared by observations, rewards, infos and :meth:`CoopArmsEnv.local_view`.
"""

from __future__ import annotations

import copy
from types import MappingProxyType
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .comm.channel import Channel
from .errors import ActionError, ScenarioError, WorldError
from .sim import kernels
from .sim.kinematics import compute_state, point_jacobian
from .sim.robots import get_robot
from .sim.world import World, display_available
from .task import rewards
from .task.events import EventSchedule
from .task.scenario import Scenario, load_scenario
from .task.topology import Topology, build_graph
from .task.trajectory import Reference, base_transforms, formation_offsets
from .views import observation
from .views.records import EnvState, LocalView, NeighbourTables, ObstaclePoint, Snapshot

__all__ = ["CentralizedEnv", "CoopArmsEnv", "parallel_env"]

_TOL = 1e-9  # numerical slack when testing limits [rad], [rad/s]
#: "human" (PyBullet's GUI) only where a display exists: checkers that try every offered mode
#: (gymnasium's check_env) must pass headless.
RENDER_MODES = ["rgb_array", "human"] if display_available() else ["rgb_array"]
_INIT_ATTEMPTS = 100


class CoopArmsEnv(ParallelEnv):
    """N redundant arms cooperating on a formation task; one agent per arm.

    Build it with :func:`coop_marl.parallel_env`. Agents are ``"arm_0" … "arm_{N-1}"``;
    actions are joint velocities [rad/s] inside the robot's limits; observations are flat
    ``float32`` vectors whose layout is :attr:`obs_layout`.

    Out-of-range actions are clipped to the velocity box and reported as
    ``velocity_limit_violation`` in ``info``; in kinematic mode a joint that would pass its
    angle limit stops at it and reports ``joint_limit_violation``. Actions for agents that are
    no longer in :attr:`agents` are ignored (PettingZoo convention).
    """

    metadata = {"name": "coop_marl_v0", "render_modes": RENDER_MODES, "is_parallelizable": True}

    def __init__(self, scenario: Scenario, render_mode: str | None = None):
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
        self.robot = get_robot(scenario.robot)
        n, m = scenario.num_arms, self.robot.dof
        t = scenario.topology
        self.topology: Topology = build_graph(
            t.kind, n, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub
        )
        self.bases = base_transforms(scenario, self.robot)
        self.offsets, centroid = formation_offsets(scenario, self.robot, self.bases)
        self.reference = Reference(scenario.reference, centroid)
        self.schedule = EventSchedule(scenario, self.topology)
        self.rho = self.schedule.rho()
        self.world = World(
            self.robot,
            self.bases,
            scenario.obstacles,
            scenario.physics,
            scenario.dt,
            scenario.dynamics,
            gui=render_mode == "human",
            arms_per_world=scenario.arms_per_world,
        )
        self.possible_agents = [f"arm_{i}" for i in range(n)]
        self.agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self._set_agents([])
        self.max_cycles = scenario.max_cycles
        self._lower, self._upper = self.robot.lower_array, self.robot.upper_array
        self._vmax = self.robot.velocity_array
        for arr in (self._lower, self._upper, self._vmax, self.offsets):
            arr.flags.writeable = False
        self._all_rows = np.arange(n)
        w = scenario.reward
        self._reward_weights = np.array([w.w_error, w.w_manipulability, w.w_effort, w.w_limit, w.w_intrusion, w.w_collision])
        self.channel = Channel(max((ev.delay for ev in scenario.events if ev.kind == "delay"), default=0))
        #: neighbour slots of every observation (the scenario's ``neighbor_slots`` or the default)
        self.num_slots = observation.slots_for(scenario.neighbor_slots, self.topology.max_degree)
        self._build_layout()
        self._build_neighbour_tables()
        self._make_obs_template()
        vmax = self._vmax.astype(np.float32)
        self._action_spaces = {a: spaces.Box(-vmax, vmax, dtype=np.float32) for a in self.possible_agents}
        lo = np.full(self.obs_dim, -np.inf, dtype=np.float32)
        hi = np.full(self.obs_dim, np.inf, dtype=np.float32)
        for key in ("rho", "neighbor_mask"):
            lo[self.obs_layout[key]], hi[self.obs_layout[key]] = 0.0, 1.0
        self._obs_spaces = {a: spaces.Box(lo, hi, dtype=np.float32) for a in self.possible_agents}
        state_dim = n * (2 * m + 6) + 6 + 3 * len(scenario.obstacles)
        self.state_space = spaces.Box(-np.inf, np.inf, (state_dim,), dtype=np.float32)
        self.np_random, _ = seeding.np_random(None)
        self._snapshot: Snapshot | None = None
        self._views_of: Snapshot | None = None
        self._views: dict = {}
        self._annotations: dict[str, dict[str, Any]] = {}
        self._steps = 0
        self._t = 0.0

    # --- spaces -------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def _build_layout(self) -> None:
        self.obs_layout: dict[str, slice] = observation.layout(self.robot.dof, self.num_slots)
        self.obs_dim = max(s.stop for s in self.obs_layout.values())
        self._obs_offsets = observation.kernel_offsets(self.obs_layout)

    def _build_neighbour_tables(self) -> None:
        """Neighbour slots, A and the observation template from the current communication state
        (events change it)."""
        self.comm = NeighbourTables.build(self.schedule.adjacency(), self.schedule.rho(), self.num_slots)
        self.rho = self.comm.rho
        self._informed = self.rho.astype(bool)
        if hasattr(self, "obs_layout"):
            self._make_obs_template()

    def _make_obs_template(self) -> None:
        self._obs_template = observation.template(self.obs_layout, self.comm, self.scenario.gains.d_influence)

    @property
    def fired_events(self) -> tuple[str, ...]:
        """What the scheduled events of the last step did, in words (``"arm_5 leaves"``); kept
        out of ``info`` so that infos stay numeric."""
        return self._fired

    def current_neighbors(self, i: int) -> tuple[int, ...]:
        """Arm i's neighbours now (the topology's, less dropped links and absent arms)."""
        return self.comm.neighbors[i]

    @property
    def current_adjacency(self) -> np.ndarray:
        """The weight matrix A in force now (N×N; see :meth:`EventSchedule.adjacency`)."""
        return self.comm.A

    # --- episode --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        rng, s = self.np_random, self.scenario
        n, m = s.num_arms, self.robot.dof
        margin = s.gains.epsilon
        self._t, self._steps = 0.0, 0
        self._annotations = {}
        self.schedule.reset()
        self._build_neighbour_tables()
        self.channel.reset()
        self._fired: tuple[str, ...] = ()
        # Draw initial configurations until no arm starts closer than d_safe to anything.
        for _ in range(_INIT_ATTEMPTS):
            noise = rng.uniform(-s.init.q_noise, s.init.q_noise, size=(n, m))
            q0 = np.clip(np.asarray(self.robot.home) + noise, self._lower + margin, self._upper - margin)
            self.world.reset(q0, 0.0)
            self.channel.reset()
            self._snapshot = self._observe_world("reset")
            if self._snapshot.min_distance.min() >= s.gains.d_safe:
                break
        else:
            prox = self._snapshot.proximity
            k = int(np.argmin(prox.distance))
            raise ScenarioError(
                f"scenario {s.id!r}: arm_{prox.arm[k]} starts {prox.distance[k]:.3f} m from "
                f"{prox.other[k]} (d_safe = {s.gains.d_safe} m) in all {_INIT_ATTEMPTS} initial "
                "configurations drawn; move the obstacle or the arms apart"
            )
        self._set_agents([a for a, on in zip(self.possible_agents, self.schedule.active) if on])
        flags = np.zeros(n, dtype=bool)
        obs, infos = self._observations(), self._infos(flags, flags, self._snapshot.min_distance <= 0.0)
        if len(self.agents) < n:  # arms absent from the start have no agent yet
            obs, infos = {a: obs[a] for a in self.agents}, {a: infos[a] for a in self.agents}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if self._snapshot is None:
            raise ActionError("step() before reset(); call env.reset(seed=...) first")
        if not self.agents:
            raise ActionError("every agent is done; call env.reset() to start a new episode")
        u, vel_violation = self._validate_actions(actions)
        s = self.scenario
        self._t = (self._steps + 1) * s.dt
        stopped = self.world.apply(u, self._t)
        self._steps += 1
        fired = self.schedule.fire(self._steps) if self.schedule.by_step else ()
        left, joined = [], []
        if fired:
            self._build_neighbour_tables()
            left = [f"arm_{ev.arm}" for ev in fired if ev.kind == "leave"]
            joined = [f"arm_{ev.arm}" for ev in fired if ev.kind == "join"]
            self._fired = tuple(ev.describe() for ev in fired)
        else:
            self._fired = ()
        self._snapshot = snap = self._observe_world("step")
        if s.physics == "kinematic":
            joint_violation = stopped
            u = self.world.dq
        else:
            joint_violation = np.empty(len(u), dtype=bool)
            kernels.outside_limits(snap.true.q, self._lower, self._upper, _TOL, joint_violation)
        collision = snap.min_distance <= 0.0
        rewards = self._rewards(u, joint_violation, vel_violation).tolist()
        agents = self.agents + joined if joined else self.agents
        if s.terminate_on_collision:
            terminated = {a: bool(collision[self.agent_index[a]]) for a in agents}
        else:
            terminated = dict.fromkeys(agents, False)
        for a in left:
            terminated[a] = True
        out_of_time = self._steps >= self.max_cycles
        truncated = dict.fromkeys(agents, out_of_time)
        obs = self._observations()
        infos = self._infos(joint_violation, vel_violation, collision)
        if self._annotations:
            for a, extra in self._annotations.items():
                infos[a].update(extra)
            self._annotations = {}
        if len(agents) < len(self.possible_agents):  # report live agents only
            obs, infos = {a: obs[a] for a in agents}, {a: infos[a] for a in agents}
        rewards = dict(zip(self.possible_agents, rewards)) if len(agents) == len(rewards) else {a: rewards[self.agent_index[a]] for a in agents}
        if out_of_time:
            done = agents
        elif left or s.terminate_on_collision:
            done = [a for a in agents if terminated[a]]
        else:
            done = []
        if done or joined:
            self._set_agents([a for a in agents if a not in done])
        return obs, rewards, terminated, truncated, infos

    def _set_agents(self, agents: list[str]) -> None:
        self.agents = agents
        self._agent_set = set(agents)
        self._live_index = np.array([self.agent_index[a] for a in agents], dtype=int)
        self._live = np.zeros(len(self.possible_agents), dtype=bool)
        self._live[self._live_index] = True

    def _validate_actions(self, actions: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict agent → joint velocities; got {type(actions).__name__}")
        n, m = self.scenario.num_arms, len(self._vmax)
        if actions.keys() != self._agent_set:  # the common case: exactly the live agents
            unknown = [a for a in actions if a not in self.agent_index]
            if unknown:
                raise ActionError(f"actions for unknown agents {unknown}; agents are {self.possible_agents}")
            missing = [a for a in self.agents if a not in actions]
            if missing:
                raise ActionError(
                    f"no action for live agents {missing}; give every agent in env.agents an action "
                    "(zeros to hold still)"
                )
        u, over = np.zeros((n, m)), np.zeros(n, dtype=bool)
        try:  # fast path: one array for all live agents
            stacked = np.array([actions[a] for a in self.agents])
        except (TypeError, ValueError):
            stacked = None
        if (stacked is not None and stacked.dtype.kind in "iuf" and stacked.shape == (len(self.agents), m)
                and kernels.clip_commands(stacked.astype(float, copy=False), self._live_index, self._vmax, _TOL, u, over)):
            return u, over
        for agent in self.agents:
            a = actions[agent]
            try:
                raw = np.asarray(a)
            except (TypeError, ValueError):
                raw = np.asarray(None)
            if raw.dtype.kind not in "iuf":
                raise ActionError(
                    f"action of {agent} is not a real number array: {a!r} (dtype {raw.dtype}); "
                    f"expected {m} joint velocities [rad/s] as floats"
                )
            arr = raw.astype(float)
            if arr.shape != (m,):
                raise ActionError(f"action of {agent} has shape {arr.shape}; expected ({m},) joint velocities [rad/s]")
            if not np.all(np.isfinite(arr)):
                raise ActionError(f"action of {agent} is not finite: {arr.tolist()}; the world was not changed")
            u[self.agent_index[agent]] = arr
        kernels.clip_commands(u.copy(), self._all_rows, self._vmax, _TOL, u, over)
        return u, over

    # --- once-per-step computation ------------------------------------------------------------
    def _observe_world(self, estimate: Literal["reset", "step", "hold"]) -> Snapshot:
        """This step's snapshot. ``estimate``: start the reference observer afresh, advance it
        one period, or keep the current estimates (time did not advance)."""
        s, w = self.scenario, self.world
        q, dq = w.q, w.dq
        true = compute_state(self.robot.chain, self.bases, q, dq)
        measured = true
        sigma = s.dynamics.sensor_noise if s.physics == "dynamic" else 0.0
        if sigma > 0:
            rng = self.np_random
            qn = q + rng.normal(0.0, sigma, q.shape)
            dqn = dq + rng.normal(0.0, sigma / s.dt, dq.shape)
            measured = compute_state(self.robot.chain, self.bases, qn, dqn)
        prox = w.proximity(true.origins, true.ee, s.gains.d_influence)
        r_d, v_d = self.reference(self._t)
        n = s.num_arms
        delta, error = np.empty((n, 3)), np.empty(n)
        rewards.tracking(true.ee, self.offsets, r_d, delta, error)
        measured_delta = delta if measured is true else measured.ee - self.offsets
        est = self.channel.estimates(estimate, self._snapshot, self.comm, s.observer.gain, s.dt, self._informed,
                                     self.schedule.active, measured_delta, r_d, v_d)
        sch = self.schedule
        received = self.channel.transmit(np.concatenate([measured_delta, est.reshape(n, 9)], axis=1), sch.delay, sch.sigma,
                                         self.np_random)
        return Snapshot(
            t=self._t,
            true=true,
            measured=measured,
            delta=delta,
            measured_delta=measured_delta,
            received=received[:, :3],
            reference=r_d,
            reference_velocity=v_d,
            tracking_error=error,
            proximity=prox,
            min_distance=prox.min_distance(n),
            estimate=est,
            received_estimate=received[:, 3:].reshape(n, 3, 3),
        )

    def _observations(self) -> dict[str, np.ndarray]:
        out = observation.assemble(self._obs_template, self.obs_layout, self._obs_offsets, self._snapshot, self.comm,
                                   self._lower, self._upper, self.scenario.gains.d_influence)
        return dict(zip(self.possible_agents, out))

    def _rewards(self, u, joint_violation, vel_violation) -> np.ndarray:
        """Every arm's reward (:func:`coop_marl.task.rewards.step_rewards`); ``mode="team"``: the live arms' mean."""
        snap = self._snapshot
        r = np.empty(len(u))
        rewards.step_rewards(snap.tracking_error, snap.true.manipulability, u, joint_violation, vel_violation,
                             snap.min_distance, self.scenario.gains.d_safe, self._reward_weights, r)
        if self.scenario.reward.mode == "team":
            r = np.full_like(r, r[self._live].mean() if self._live.any() else 0.0)
        return r

    def _infos(self, joint_violation, vel_violation, collision) -> dict[str, dict[str, Any]]:
        snap, d_safe = self._snapshot, self.scenario.gains.d_safe
        columns = zip(self.possible_agents, snap.tracking_error.tolist(), snap.true.manipulability.tolist(),
                      snap.min_distance.tolist(), joint_violation.tolist(), vel_violation.tolist(), collision.tolist())
        return {
            a: {
                "tracking_error": e,
                "manipulability": mu,
                "min_obstacle_distance": d,
                "joint_limit_violation": jv,
                "velocity_limit_violation": vv,
                "collision": c,
                # the safe-RL cost (Safety-Gymnasium convention): one per constraint broken this step
                "cost": float(jv + vv + (d < d_safe)),
            }
            for a, e, mu, d, jv, vv, c in columns
        }

    # --- structured access --------------------------------------------------------------------
    def local_view(self, agent: str, *, centralised: bool = False) -> LocalView:
        """The structured local information of ``agent`` (what a controller may know).

        ``centralised=True`` is the all-to-all baseline's view (``qp_central``): every other
        arm's δ_j and the reference, as if the graph were complete and every arm informed.
        """
        if self._snapshot is None:
            raise ActionError("local_view() before reset(); call env.reset(seed=...) first")
        if agent not in self.agent_index:
            raise ActionError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        # Views are immutable: a second caller in the same step (the residual projection after
        # the QP) gets the same one.
        if self._views_of is not self._snapshot:
            self._views_of, self._views = self._snapshot, {}
            _freeze(self._snapshot)
        key = (agent, centralised)
        if key not in self._views:
            self._views[key] = self._local_view(agent, centralised)
        return self._views[key]

    def _local_view(self, agent: str, centralised: bool) -> LocalView:
        i, snap, s = self.agent_index[agent], self._snapshot, self.scenario
        meas = snap.measured
        informed = bool(self.rho[i]) or centralised
        heard = [j for j in range(s.num_arms) if j != i and self.schedule.active[j]] if centralised else self.comm.neighbors[i]
        prox = snap.proximity
        points = []
        for k in (np.flatnonzero(prox.arm == i) if len(prox) else ()):
            J = point_jacobian(meas.axes[i], meas.origins[i], prox.point[k], int(prox.joints[k]))
            points.append(
                ObstaclePoint(
                    float(prox.distance[k]), prox.normal[k].copy(), J, prox.other_velocity[k].copy(),
                    prox.point[k].copy(), prox.other[k],
                )
            )
        # Views into this step's snapshot arrays, which are never written after creation.
        return LocalView(
            agent=agent,
            q=meas.q[i],
            dq=meas.dq[i],
            ee_position=meas.ee[i],
            offset=self.offsets[i],
            delta=snap.measured_delta[i],
            jacobian=meas.jacobian[i],
            manipulability=float(meas.manipulability[i]),
            manipulability_gradient=meas.manipulability_gradient[i],
            neighbor_deltas=MappingProxyType({self.possible_agents[j]: snap.received[j] for j in heard}),
            reference_estimate=snap.estimate[i],
            neighbor_estimates=MappingProxyType({self.possible_agents[j]: snap.received_estimate[j] for j in heard}),
            rho=int(informed),
            reference=snap.reference if informed else None,
            reference_velocity=snap.reference_velocity if informed else None,
            joint_limits=(self._lower, self._upper),
            velocity_limits=self._vmax,
            obstacle_points=tuple(points),
            dt=s.dt,
            gains=s.gains,
            feedforward=s.reference.feedforward,
        )

    def save_state(self) -> EnvState:
        """A token of the whole episode state: PyBullet's, and the env's own (time, event
        schedule, message buffers, RNG, agents). :meth:`restore_state` continues from it bit
        for bit. Tokens live as long as this env (PyBullet keeps its part in memory)."""
        if self._snapshot is None:
            raise ActionError("save_state() before reset(); call env.reset(seed=...) first")
        sch = self.schedule
        return EnvState(
            bullet=self.world.save(),
            q=self.world.q.copy(), dq=self.world.dq.copy(), command=self.world._command.copy(),
            t=self._t, steps=self._steps, agents=tuple(self.agents),
            schedule=(sch.active.copy(), set(sch.ever_left), set(sch.down), sch.informed, sch.sigma, sch.delay),
            sent=tuple(self.channel.history), rng=copy.deepcopy(self.np_random.bit_generator.state),
            snapshot=self._snapshot, fired=self._fired, annotations=copy.deepcopy(self._annotations),
        )

    def restore_state(self, token: EnvState) -> None:
        """Return to the state saved by :meth:`save_state`."""
        if not isinstance(token, EnvState):
            raise ActionError(f"restore_state() takes a token from save_state(); got {type(token).__name__}")
        self.world.restore(token.bullet, token.q, token.dq, token.command)
        self._t, self._steps = token.t, token.steps
        sch = self.schedule
        active, left, down, sch.informed, sch.sigma, sch.delay = token.schedule
        sch.active, sch.ever_left, sch.down = active.copy(), set(left), set(down)
        self._build_neighbour_tables()
        self.channel.history = list(token.sent)
        self.np_random.bit_generator.state = copy.deepcopy(token.rng)
        self._snapshot, self._fired = token.snapshot, token.fired
        self._annotations = copy.deepcopy(token.annotations)
        self.world.move_obstacles(self._t)
        self._set_agents(list(token.agents))

    def set_arm_state(self, agent: str, q, dq=None) -> None:
        """Overwrite one arm's joint angles [rad] (and velocities [rad/s], default 0) in place.

        The observations, infos and local views are recomputed at once; time does not advance.
        """
        if self._snapshot is None:
            raise ActionError("set_arm_state() before reset(); call env.reset(seed=...) first")
        i = self.agent_index[agent]
        q_all, dq_all = self.world.q.copy(), self.world.dq.copy()
        q_all[i] = q
        dq_all[i] = 0.0 if dq is None else dq
        self.world.set_joint_state(q_all, dq_all)
        self._snapshot = self._observe_world("hold")

    def annotate(self, agent: str, info: dict[str, Any]) -> None:
        """Add entries to ``agent``'s info of the next ``step`` (how a policy reports, e.g. QP status)."""
        self._annotations.setdefault(agent, {}).update(info)

    def state(self) -> np.ndarray:
        """Global state: every arm's q, dq, tool point and δ, then r_d, ṙ_d and obstacle centres."""
        snap = self._snapshot
        if snap is None:
            raise ActionError("state() before reset(); call env.reset(seed=...) first")
        parts = [snap.true.q, snap.true.dq, snap.true.ee, snap.delta]
        flat = np.concatenate([p.reshape(-1) for p in parts])
        extra = [snap.reference, snap.reference_velocity, self.world.obstacle_position.reshape(-1)]
        return np.concatenate([flat, *extra]).astype(np.float32)

    # --- rendering and lifetime ------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode; pass render_mode='rgb_array' to the env")
            return None
        snap = self._snapshot
        if snap is not None:
            self.world.set_marker("reference", snap.reference, 0.025, (1.0, 0.1, 0.1, 1.0))
            for i in range(self.scenario.num_arms):
                self.world.set_marker(f"target_{i}", snap.reference + self.offsets[i], 0.015, (0.1, 0.9, 0.1, 0.8))
        if self.render_mode == "human":
            return None
        cam = self.scenario.camera
        extent = float(np.max(np.linalg.norm(self.bases[:, :2, 3], axis=1), initial=0.0)) + 1.0
        target = cam.target if cam.target is not None else (0.0, 0.0, 0.35)
        distance = cam.distance if cam.distance is not None else max(2.0, 1.6 * extent)
        return self.world.render(cam.width, cam.height, target, distance, cam.yaw, cam.pitch)

    def close(self) -> None:
        """Free the PyBullet client. Safe to call more than once."""
        self.world.close()

    # A PyBullet client cannot travel between processes: a pickled env carries its scenario
    # and rebuilds a fresh world when unpickled (call reset() before use).
    def __getstate__(self) -> dict:
        return {"scenario": self.scenario, "render_mode": self.render_mode}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["scenario"], state["render_mode"])


def _freeze(snap: Snapshot) -> None:
    """Make the snapshot arrays that local views hand out slices of read-only (done once per
    step, when the first view is asked for: a step nobody looks into costs nothing)."""
    for state in (snap.true,) if snap.measured is snap.true else (snap.true, snap.measured):
        for arr in (state.q, state.dq, state.ee, state.jacobian, state.manipulability_gradient, state.axes, state.origins):
            arr.flags.writeable = False
    for arr in (snap.measured_delta, snap.received, snap.estimate, snap.received_estimate, snap.reference, snap.reference_velocity):
        arr.flags.writeable = False


def parallel_env(scenario: str | Scenario = "ring4", render_mode: str | None = None, **overrides: Any) -> CoopArmsEnv:
    """A :class:`CoopArmsEnv` of a bundled scenario name, a TOML path or a Scenario.

    Keyword arguments override scenario fields (``num_arms=6``, ``topology="star"``,
    ``c0=2.0``, ``reference="static"`` …); see :meth:`Scenario.with_overrides`.
    """
    return CoopArmsEnv(load_scenario(scenario, **overrides), render_mode=render_mode)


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
