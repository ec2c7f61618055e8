"""The N arms of a scenario as one system: their PyBullet world, graph, events, message channel,
reference and formation, stepped and sensed once per step.

:class:`ArmSystem` knows arms by index; :class:`~coop_marl.env.CoopArmsEnv` is the PettingZoo
adapter over it (agent names, spaces, the dicts of a step). The kinematic state is computed once
per step (a :class:`~coop_marl.views.records.Snapshot`) and shared by observations, rewards,
infos and local views.
"""

from __future__ import annotations

import contextlib
import copy
from contextvars import ContextVar
from typing import Literal

import numpy as np

from .comm.channel import MESSAGE_BYTES, RELAY_BYTES, Channel
from .comm.protocol import EventTriggered
from .errors import ScenarioError
from .sim import kernels
from .sim.kinematics import compute_state
from .sim.robots import get_robot
from .sim.world import World
from .task import rewards
from .task.events import EventSchedule
from .task.scenario import Scenario
from .task.topology import Topology, build_graph
from .task.trajectory import Reference, base_transforms, formation_offsets
from .views import observation
from .views.local import LocalViews
from .views.records import EnvState, LocalView, NeighbourTables, Snapshot

__all__ = ["TOL", "ArmSystem", "reusing"]

#: a world the next ArmSystem built here may take instead of building its own (:func:`reusing`)
_SPARE: ContextVar[list | None] = ContextVar("coop_marl_spare_world", default=None)


@contextlib.contextmanager
def reusing(world: World | None):
    """Let the first :class:`ArmSystem` built inside take ``world`` (another draw's, detached with
    :meth:`ArmSystem.detach_world`) when :meth:`World.can_relayout` allows, moving its arms and
    making its obstacles anew instead of loading every arm again; a world nobody took is closed
    on leaving. ``None``: nothing to reuse."""
    held = [world]
    token = _SPARE.set(held if world is not None else None)
    try:
        yield
    finally:
        _SPARE.reset(token)
        if held[0] is not None:
            held[0].close()

TOL = 1e-9  # numerical slack when testing limits [rad], [rad/s]
_INIT_ATTEMPTS = 100
DRIFT_SCALE = 1e-5  # [m]: the unit of the send mode's message_drift, log10(1 + e / DRIFT_SCALE)


class ArmSystem:
    """The arms of ``scenario`` in one world (``gui``: PyBullet's GUI instead of a headless client;
    ``send``: observations carry message ages for an env whose actions decide sending)."""

    def __init__(self, scenario: Scenario, gui: bool = False, send: bool = False):
        self.scenario = s = scenario
        self.robot = get_robot(s.robot)
        n = s.num_arms
        t = s.topology
        self.topology: Topology = build_graph(t.kind, n, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub)
        self.bases = base_transforms(s, self.robot)
        self.offsets, centroid = formation_offsets(s, self.robot, self.bases)
        self.reference = Reference(s.reference, centroid)
        self.schedule = EventSchedule(s, self.topology)
        spare = _SPARE.get()
        if spare is not None and spare[0] is not None and not gui and spare[0].can_relayout(self.robot, n, s.physics):
            self.world, spare[0] = spare[0], None  # another draw's world: its arms moved, not loaded again
            self.world.relayout(self.bases, s.obstacles, s.dt)
        else:
            self.world = World(self.robot, self.bases, s.obstacles, s.physics, s.dt, s.dynamics, gui=gui,
                               arms_per_world=s.arms_per_world)
        self.channel = Channel(n, self.topology.edges, self.schedule.channels(), s.dt)
        self.lower, self.upper = self.robot.lower_array, self.robot.upper_array
        self.vmax = self.robot.velocity_array
        for arr in (self.lower, self.upper, self.vmax, self.offsets):
            arr.flags.writeable = False
        #: the reward of a step (:class:`~coop_marl.task.rewards.Reward`)
        self.reward = rewards.Reward(s.reward)
        #: neighbour slots of every observation (the scenario's ``neighbor_slots`` or the default)
        self.num_slots = observation.slots_for(s.neighbor_slots, self.topology.max_degree)
        self.obs_layout: dict[str, slice] = observation.layout(self.robot.dof, self.num_slots, send)
        self.send = send
        self.obs_dim = max(sl.stop for sl in self.obs_layout.values())
        self.obs_offsets = observation.kernel_offsets(self.obs_layout)
        #: what each arm may know of this step, structured (:class:`~coop_marl.views.local.LocalViews`)
        self.views = LocalViews(self)
        self.rebuild_tables()
        self.snapshot: Snapshot | None = None
        self._memo_of: Snapshot | None = None
        self._memo: dict = {}
        self.steps = 0
        self.t = 0.0

    # --- communication state ------------------------------------------------------------------
    def rebuild_tables(self) -> None:
        """Neighbour slots, A and the observation template from the communication state in force
        (events change it)."""
        self.comm = NeighbourTables.build(self.schedule.neighbors(), self.schedule.rho(), self.num_slots)
        self.channel.use_tables(self.comm)
        self.views.tables_changed()
        self.rho = self.comm.rho
        self.informed = self.rho.astype(bool)
        self.obs_template = observation.template(self.obs_layout, self.comm, self.scenario.gains.d_influence)

    # --- an episode ---------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator) -> Snapshot:
        """Time 0, the schedule rewound, initial configurations drawn from ``rng`` until no arm
        starts closer than d_safe to anything."""
        s, n, m = self.scenario, self.scenario.num_arms, self.robot.dof
        margin = s.gains.epsilon
        self.t, self.steps = 0.0, 0
        self.schedule.reset()
        self.rebuild_tables()
        self.channel.reset()
        for _ in range(_INIT_ATTEMPTS):
            noise = rng.uniform(-s.init.q_noise, s.init.q_noise, size=(n, m))
            q0 = np.clip(np.asarray(self.robot.home) + noise, self.lower + margin, self.upper - margin)
            self.world.reset(q0, 0.0)
            self.channel.reset()
            self.snapshot = self.observe("reset", rng)
            if self.snapshot.min_distance.min() >= s.gains.d_safe:
                return self.snapshot
        prox = self.snapshot.proximity
        k = int(np.argmin(prox.distance))
        raise ScenarioError(
            f"scenario {s.id!r}: arm_{prox.arm[k]} starts {prox.distance[k]:.3f} m from "
            f"{prox.other[k]} (d_safe = {s.gains.d_safe} m) in all {_INIT_ATTEMPTS} initial "
            "configurations drawn; move the obstacle or the arms apart"
        )

    def advance(self, u: np.ndarray, rng: np.random.Generator):
        """Command every arm's joint velocities ``u`` (N, m) [rad/s] for one period, fire the
        events of the new step and sense it. Returns (the commands as applied — kinematic mode
        stops a joint at its limit —, joint-limit violations, the events fired)."""
        self.t = (self.steps + 1) * self.scenario.dt
        stopped = self.world.apply(u, self.t)
        self.steps += 1
        fired = self.schedule.fire(self.steps) if self.schedule.by_step else ()
        if fired:
            self.rebuild_tables()
        self.snapshot = snap = self.observe("step", rng)
        if self.scenario.physics == "kinematic":
            return self.world.dq, stopped, fired
        joint_violation = np.empty(len(u), dtype=bool)
        kernels.outside_limits(snap.true.q, self.lower, self.upper, TOL, joint_violation)
        return u, joint_violation, fired

    def observe(self, estimate: Literal["reset", "step", "hold"], rng: np.random.Generator) -> Snapshot:
        """This step's snapshot. ``estimate``: start the reference observer afresh, advance it
        one period, or keep the current estimates (time did not advance)."""
        s, w = self.scenario, self.world
        q, dq = w.q, w.dq
        true = compute_state(self.robot.chain, self.bases, q, dq)
        measured = true
        sigma = s.dynamics.sensor_noise if s.physics == "dynamic" else 0.0
        if sigma > 0:
            qn = q + rng.normal(0.0, sigma, q.shape)
            dqn = dq + rng.normal(0.0, sigma / s.dt, dq.shape)
            measured = compute_state(self.robot.chain, self.bases, qn, dqn)
        prox = w.proximity(true.origins, true.ee, s.gains.d_influence)
        r_d, v_d = self.reference(self.t)
        n = s.num_arms
        delta, error = np.empty((n, 3)), np.empty(n)
        rewards.tracking(true.ee, self.offsets, r_d.reshape(1, 3), delta, error)
        measured_delta = delta if measured is true else measured.ee - self.offsets
        est, relay = self.channel.estimates(estimate, self.snapshot, s.observer.gain, s.dt, self.informed,
                                            self.schedule.active, measured_delta, r_d, v_d, self.schedule.link, self.steps)
        sch = self.schedule
        prev, rate = self.snapshot, None
        if self.channel.wants_rate:  # δ_i's velocity over the last period, for an event-triggered rule
            if estimate == "reset" or prev is None or prev.delta_rate is None:
                rate = np.zeros((n, 3))
            else:
                rate = (measured_delta - prev.measured_delta) / s.dt if estimate == "step" else prev.delta_rate
        parts = [measured_delta, est.reshape(n, 9)]
        if relay is not None:  # the relay's columns: ĵ, ŝ and the sample's step + 1
            parts += [relay.high.reshape(n, -1), relay.sample[:, None].astype(float)]
        message = np.concatenate(parts, axis=1)
        tx = self.channel.transmit(message, rate, self.steps, sch.link, sch.sigma, sch.active, rng)
        received, received_est = tx.broadcast[:, :3], tx.broadcast[:, 3:].reshape(n, 3, 3)
        return Snapshot(
            t=self.t, true=true, measured=measured, delta=delta, measured_delta=measured_delta, received=received,
            reference=r_d, reference_velocity=v_d, tracking_error=error, proximity=prox, min_distance=prox.min_distance(n),
            estimate=est, received_estimate=received_est, rows=tx.rows, row_of=tx.row_of, row_ages=tx.row_ages, age=tx.age,
            sent=tx.sent, link_messages=tx.link_messages, delta_rate=rate, relay=relay,
            message_bytes=MESSAGE_BYTES + (RELAY_BYTES if relay is not None else 0), collided=tx.collided,
        )

    # --- what the step gives ------------------------------------------------------------------
    def observations(self) -> np.ndarray:
        """(N, obs_dim) float32: every arm's observation row."""
        return observation.rows(self.obs_template, self.obs_layout, self.obs_offsets, self.snapshot, self.comm, self.lower,
                                self.upper, self.scenario.gains.d_influence, self.talk_rows if self.send else None)

    def talk_rows(self) -> np.ndarray:
        """(N, slots + 2) float32: what an arm that decides when to send knows of its messages, the
        columns ``neighbor_age``, ``since_sent`` and ``message_drift`` of the send mode's
        observation (:func:`coop_marl.views.observation.layout`): each neighbour slot's message
        age [steps] (0 where unused), the steps since its own last message, and log10(1 + e / 10 µm)
        with e the event-triggered rule's prediction error of its message now (the default
        horizon; the channel's quantum as the dead band)."""
        snap, ch, n = self.snapshot, self.channel, self.scenario.num_arms
        out = np.empty((n, self.num_slots + 2), dtype=np.float32)
        out[:, : self.num_slots] = snap.age * self.comm.slot_mask
        out[:, self.num_slots] = self.steps - ch.last_step
        out[:, -1] = np.log10(1.0 + self.drift(EventTriggered.horizon) / DRIFT_SCALE)
        return out

    def drift(self, horizon: float) -> np.ndarray:
        """(N,) [m] how far every arm's message now is from what its receivers predict of its last
        one (:meth:`~coop_marl.comm.channel.Channel.prediction_error` over ``horizon`` [s], the
        channel's quantum as the dead band)."""
        snap, ch, n = self.snapshot, self.channel, self.scenario.num_arms
        ch.write_down()
        message = np.concatenate([snap.measured_delta, snap.estimate.reshape(n, 9)], axis=1)
        return ch.prediction_error(self.steps, message, horizon, ch.link.quantum)

    def rewards(self, u, joint_violation, vel_violation, live: np.ndarray) -> np.ndarray:
        """Every arm's reward (:class:`~coop_marl.task.rewards.Reward`; ``mode="team"``: the mean
        over the ``live`` arms)."""
        snap = self.snapshot
        return self.reward(snap.tracking_error, snap.true.manipulability, u, joint_violation, vel_violation,
                           snap.min_distance, self.scenario.gains.d_safe, snap.sent, live)

    def local_view(self, i: int, names: list[str], centralised: bool = False) -> LocalView:
        """Arm i's local view (``names``: the agents' names by arm); the same object for every
        caller of one step (:class:`~coop_marl.views.local.LocalViews`)."""
        return self.views.view(i, names, centralised)

    def privileged_view(self, i: int, names: list[str]) -> LocalView:
        """Arm i's view with what no arm can know (:meth:`~coop_marl.views.local.LocalViews.privileged`)."""
        return self.views.privileged(i, names)

    def build_view(self, i: int, names: list[str], centralised: bool) -> LocalView:
        """Arm i's local view built anew, not kept (for measuring its cost)."""
        return self.views.build(i, names, centralised)

    def step_memo(self) -> dict:
        """A dict that lives as long as this step's snapshot: what several callers of one step
        build from it once (the compiled controller's and projection's terms)."""
        if self._memo_of is not self.snapshot:
            self._memo_of, self._memo = self.snapshot, {}
        return self._memo

    def heard_tables(self, centralised: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What every arm's local view holds of its neighbours, as arrays for compiled passes:
        ``(rows, index, mask, ages, informed)`` — the messages (R, 12), the row each neighbour
        slot reads (N, D) in the order of :meth:`local_view`'s neighbours, which slots are used,
        their ages [steps] and whether each arm is informed (ρ_i = 1). ``centralised``: every
        other arm in the system as an all-to-all listener hears it, every arm informed (the
        view of ``local_view(..., centralised=True)``)."""
        snap = self.snapshot
        if not centralised:
            return snap.rows, snap.row_of, self.comm.slot_mask, snap.age, self.informed
        memo = self.step_memo()
        found = memo.get("centralised")
        if found is None:
            n = self.scenario.num_arms
            rows = np.concatenate([snap.received, snap.received_estimate.reshape(n, 9)], axis=1)
            mask = np.repeat(self.schedule.active[None, :], n, axis=0)
            np.fill_diagonal(mask, False)
            age = self.steps - max(0, self.steps - self.schedule.delay)
            index = np.repeat(np.arange(n, dtype=np.int64)[None, :], n, axis=0)
            found = memo["centralised"] = (rows, index, mask, np.full((n, n), age, dtype=np.int64), np.ones(n, dtype=np.bool_))
        return found

    def state(self) -> np.ndarray:
        """Global state: every arm's q, dq, tool point and δ, then r_d, ṙ_d and obstacle centres."""
        snap = self.snapshot
        parts = [snap.true.q, snap.true.dq, snap.true.ee, snap.delta]
        flat = np.concatenate([p.reshape(-1) for p in parts])
        extra = [snap.reference, snap.reference_velocity, self.world.obstacle_position.reshape(-1)]
        return np.concatenate([flat, *extra]).astype(np.float32)

    # --- state in place -----------------------------------------------------------------------
    def save(self, rng: np.random.Generator, **env_part) -> EnvState:
        """A token of the system's state and ``rng``'s (``env_part``: the adapter's own fields of
        :class:`EnvState`)."""
        sch = self.schedule
        return EnvState(
            bullet=self.world.save(), q=self.world.q.copy(), dq=self.world.dq.copy(), command=self.world.command.copy(),
            t=self.t, steps=self.steps,
            schedule=(sch.active.copy(), set(sch.ever_left), set(sch.down), sch.informed, sch.sigma, sch.link),
            sent=self.channel.save(), rng=copy.deepcopy(rng.bit_generator.state), snapshot=self.snapshot, **env_part,
        )

    def restore(self, token: EnvState, rng: np.random.Generator) -> None:
        """Return to ``token``'s state (``rng`` too)."""
        self.world.restore(token.bullet, token.q, token.dq, token.command)
        self.t, self.steps = token.t, token.steps
        sch = self.schedule
        active, left, down, sch.informed, sch.sigma, sch.link = token.schedule
        sch.active, sch.ever_left, sch.down = active.copy(), set(left), set(down)
        self.rebuild_tables()
        self.channel.restore(token.sent)
        rng.bit_generator.state = copy.deepcopy(token.rng)
        self.snapshot = token.snapshot
        self._memo_of = None  # what was built from the snapshot may have been overwritten since
        self.world.move_obstacles(self.t)

    def set_arm_state(self, i: int, q, dq, rng: np.random.Generator) -> None:
        """Overwrite arm i's joint angles [rad] and velocities [rad/s]; the snapshot is sensed
        again at once (time does not advance)."""
        q_all, dq_all = self.world.q.copy(), self.world.dq.copy()
        q_all[i] = q
        dq_all[i] = dq
        self.world.set_joint_state(q_all, dq_all)
        self.snapshot = self.observe("hold", rng)

    # --- rendering and lifetime ---------------------------------------------------------------
    def render(self, frame: bool = True) -> np.ndarray | None:
        """Mark the reference and targets, then an ``rgb_array`` frame (``frame=False``: only the
        markers, for the GUI)."""
        snap = self.snapshot
        if snap is not None:
            self.world.set_marker("reference", snap.reference, 0.025, (1.0, 0.1, 0.1, 1.0))
            for i in range(self.scenario.num_arms):
                self.world.set_marker(f"target_{i}", snap.reference + self.offsets[i], 0.015, (0.1, 0.9, 0.1, 0.8))
        if not frame:
            return None
        cam = self.scenario.camera
        extent = float(np.max(np.linalg.norm(self.bases[:, :2, 3], axis=1), initial=0.0)) + 1.0
        target = cam.target if cam.target is not None else (0.0, 0.0, 0.35)
        distance = cam.distance if cam.distance is not None else max(2.0, 1.6 * extent)
        return self.world.render(cam.width, cam.height, target, distance, cam.yaw, cam.pitch)

    def close(self) -> None:
        if self.world is not None:
            self.world.close()

    def detach_world(self) -> World | None:
        """This system's world, handed over (:func:`reusing`): closing the system leaves it open."""
        world, self.world = self.world, None
        return world
