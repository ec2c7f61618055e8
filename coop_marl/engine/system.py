"""One system over the arms of K scenario copies: the vector engine (``docs/learning.md``).

Each copy keeps what is its own — its :class:`~coop_marl.system.ArmSystem` holds the copy's
PyBullet world, graph, events, channel, reference, formation and episode clock, and its own
random generator draws its initial configurations, sensor noise and channel losses — but the
arithmetic of a step runs once over the arms of every copy: the kinematic integration, forward
kinematics with J, μ and ∂μ/∂θ, δ and the tracking error, the reference observer, the messages of
the ideal channel, the observations, the rewards, and (through the same interface as an
``ArmSystem``) the batched QP and the safety projection of :mod:`coop_marl.control.batch`. What
stays per copy is what differs between copies: the reference's time, the closest-point queries
of its world, its events, and its channel's steps when they are not the ideal channel's (loss,
delay, jitter, a quantum, a rate limit, or arms that decide when to send).

Arm ``offsets[c] + i`` is arm i of copy c. Copies never see each other's arms: each copy's graph
is a block of the one system's (its neighbour slots name arms of the same copy), and its closest
points are asked of its own world. Every number is the per-copy system's operation for
operation, so the episodes are the same bit for bit (``tests/learning/test_engine.py``). The closest
points of the copies' worlds are :class:`~coop_marl.engine.distances.CopyDistances`', the
messages of their channels :class:`~coop_marl.engine.messages.CopyMessages`'.
"""

from __future__ import annotations

import numpy as np

from ..comm import observer
from ..comm.channel import MESSAGE_BYTES
from ..errors import CoopMarlError
from ..sim import kernels
from ..sim.kinematics import compute_state
from ..system import TOL, ArmSystem, reusing
from ..task import rewards
from ..task.scenario import Scenario
from ..views import observation
from ..views.records import Snapshot
from .distances import CopyDistances
from .messages import CopyMessages, Parts
from .snapshots import copy_view, join_snapshots

__all__ = ["VectorSystem", "engine_unsupported"]

def engine_unsupported(scenarios: list[Scenario]) -> str:
    """Why the copies of ``scenarios`` cannot be one :class:`VectorSystem` ('' when they can):
    they must share the robot, the control period, the gains, the observer's gain and the
    observation's width."""
    first = scenarios[0]
    for s in scenarios[1:]:
        for name in ("robot", "dt", "gains"):
            if getattr(s, name) != getattr(first, name):
                return f"scenario {s.name!r} has another {name} than {first.name!r}"
        if s.observer.gain != first.observer.gain:
            return f"scenario {s.name!r} has another observer gain than {first.name!r}"
    return ""


class VectorSystem:
    """The arms of ``scenarios`` (one copy each) as one system (module docstring).

    The interface the batched QP and projection read is an :class:`ArmSystem`'s: ``snapshot``
    (every arm's, the reference per arm), ``heard_tables``, ``step_memo``, ``lower``, ``upper``,
    ``vmax`` and ``scenario`` (the first copy's: the gains and dt they share).
    """

    def __init__(self, scenarios: list[Scenario], send: bool = False):
        why = engine_unsupported(scenarios)
        if why:
            raise CoopMarlError(f"one VectorSystem over these copies: {why}; give copies that share them")
        self.copies = [ArmSystem(s, send=send) for s in scenarios]
        if len({c.obs_dim for c in self.copies}) > 1:
            raise CoopMarlError("one VectorSystem over these copies: their observations differ in width (neighbour slots); "
                                "set neighbor_slots to one value")
        first = self.copies[0]
        self.robot, self.send = first.robot, send
        self.lower, self.upper, self.vmax = first.lower, first.upper, first.vmax
        self.obs_layout, self.obs_dim, self.num_slots = first.obs_layout, first.obs_dim, first.num_slots
        self.obs_offsets = first.obs_offsets
        self.snapshot: Snapshot | None = None
        self._memo_of: Snapshot | None = None
        self._memo: dict = {}
        self.messages = CopyMessages()
        self._layout()

    @property
    def scenario(self) -> Scenario:
        """The first copy's scenario (every copy's gains and dt are its)."""
        return self.copies[0].scenario

    def _layout(self) -> None:
        """Where each copy's arms sit, and the per-arm constants."""
        sizes = [c.scenario.num_arms for c in self.copies]
        self.sizes = sizes
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.num_arms = int(self.offsets[-1])
        self.copy_of = np.repeat(np.arange(len(sizes)), sizes)
        self.bases = np.ascontiguousarray(np.concatenate([c.bases for c in self.copies]))
        self.formation = np.ascontiguousarray(np.concatenate([c.offsets for c in self.copies]))
        self.q = np.concatenate([c.world.q for c in self.copies])
        self.dq = np.concatenate([c.world.dq for c in self.copies])
        self.distances = CopyDistances([c.world for c in self.copies], sizes, self.offsets, self.robot.link_radius)
        # copies that share a reference (its spec and centre) share its evaluation at one time
        keys: dict = {}
        self._ref_group = [keys.setdefault((c.reference.spec, tuple(c.reference.center.tolist())), len(keys)) for c in self.copies]
        self._one_reference = len(keys) == 1
        weights = [c.reward.weights for c in self.copies]
        self._pooled = [k for k, c in enumerate(self.copies) if c.reward.pooled]
        self._one_weighting = all(np.array_equal(w, weights[0]) for w in weights[1:])
        self._kinematic = all(c.scenario.physics == "kinematic" for c in self.copies)
        self._dynamic = [k for k, c in enumerate(self.copies) if c.scenario.physics == "dynamic"]
        self._eventful = [k for k, c in enumerate(self.copies) if c.schedule.by_step]  # (its table is the scenario's)
        self._noisy = [c.scenario.physics == "dynamic" and c.scenario.dynamics.sensor_noise > 0 for c in self.copies]
        self._tables()

    def replace(self, c: int, scenario: Scenario) -> None:
        """Copy c becomes a copy of ``scenario`` (same robot and arm count: a train split's next
        draw), its system built anew over its old world where that is kinematic (``reusing``:
        the arms moved, the obstacles made anew); reset it before stepping."""
        old = self.copies[c]
        if scenario.num_arms != old.scenario.num_arms or engine_unsupported([self.scenario, scenario]):
            raise CoopMarlError(f"copy {c} of a VectorSystem can become a scenario of {old.scenario.num_arms} arms that shares "
                                f"the others' robot, dt and gains; {scenario.name!r} does not")
        with reusing(old.detach_world()):  # a kinematic world of the same arms is moved, not built again
            new = ArmSystem(scenario, send=self.send)
        new.channel.protocol = old.channel.protocol
        old.close()
        self.copies[c] = new
        q, dq = self.q, self.dq  # (the other copies' joint state, which their worlds may not hold yet)
        self._layout()
        self.q, self.dq = q, dq

    # --- communication state --------------------------------------------------------------------
    def _tables(self) -> None:
        """The neighbour tables of every copy in force as one system's: slots name arms of the
        whole system (each copy's block), and the observation template."""
        cs, off = self.copies, self.offsets
        self.slots = np.concatenate([c.comm.slots + off[k] for k, c in enumerate(cs)])
        self.slot_mask = np.concatenate([c.comm.slot_mask for c in cs])
        self.rho_col = np.concatenate([c.comm.rho_col for c in cs])
        self.inv_weight = np.concatenate([c.comm.inv_weight for c in cs])
        self.informed = np.concatenate([c.informed for c in cs])
        self.degree = np.concatenate([c.channel.degree for c in cs])
        self._template = np.concatenate([c.obs_template for c in cs])
        self.no_age = np.zeros(self.slots.shape, dtype=np.int64)
        self.no_age.flags.writeable = False
        self._active = np.concatenate([c.schedule.active for c in cs])
        self.steps = np.array([c.steps for c in cs], dtype=np.int64)  # each copy's clock [steps]
        self.messages.tables(cs, self.offsets, self.steps)

    # --- an episode -------------------------------------------------------------------------------
    def reset_copies(self, which, rngs) -> None:
        """Reset copies ``which`` (each from ``rngs[c]``: its draws as its own system makes them)
        and join their first snapshots into the system's."""
        for c in which:
            self.copies[c].reset(rngs[c])
        self._tables()
        self._join(set(which))

    def _join(self, fresh: set) -> None:
        """The system's snapshot from its copies': the fresh ones' own, the others' views of the
        current one."""
        snaps = [self.copies[c].snapshot if c in fresh else self.view(c) for c in range(len(self.copies))]
        # the joint state: a fresh copy's from its world, the others' as the system holds it (their
        # worlds take it only when asked: _world_pose)
        q, dq = self.q.copy(), self.dq.copy()
        for c in fresh:
            lo, hi = self.offsets[c], self.offsets[c + 1]
            q[lo:hi], dq[lo:hi] = self.copies[c].world.q, self.copies[c].world.dq
        self.q, self.dq = q, dq
        self.snapshot = join_snapshots(snaps, self.distances.joined([s.proximity for s in snaps]))
        self._views = snaps
        self._parts = [Parts(s.rows, s.row_of, s.row_ages, s.age) for s in snaps]
        self.messages.late = {k for k, s in enumerate(snaps) if s.row_ages is not None}
        self._proximities = [s.proximity for s in snaps]

    def view(self, c: int) -> Snapshot:
        """Copy c's snapshot of this step: views of the system's rows, in its own indexing (what its
        own system would have made)."""
        found = self._views[c]
        if found is not None:
            return found
        snap, lo, hi = self.snapshot, int(self.offsets[c]), int(self.offsets[c + 1])
        own = self.copies[c]
        parts = self._parts[c]
        if parts is None:  # the ideal channel's step: one row per sender, the copy's own slots
            parts = self._parts[c] = Parts(snap.rows[lo:hi], own.comm.slots, None, own.channel.no_age)
        found = self._views[c] = copy_view(snap, lo, hi, own.t, self._proximities[c], parts)
        return found

    def sync_copies(self) -> None:
        """Give every copy's own system its view of this step (before its own methods read it:
        ``talk_rows``, ``local_view``, ``save``)."""
        for c, own in enumerate(self.copies):
            own.snapshot = self.view(c)
            self._world_pose(c)

    def _world_pose(self, c: int) -> None:
        """Copy c's world holds this step's joint state (its arms' PyBullet poses stale until
        asked for, as after its own step)."""
        w = self.copies[c].world
        lo, hi = self.offsets[c], self.offsets[c + 1]
        if self._kinematic and w.q.base is not self.q:
            w.hold_joint_state(self.q[lo:hi], self.dq[lo:hi])

    # --- a step -------------------------------------------------------------------------------------
    def advance(self, u: np.ndarray, rngs) -> tuple[np.ndarray, np.ndarray, list]:
        """Command every arm's joint velocities ``u`` (N, m) [rad/s] for one period (each copy's
        clock advances), fire each copy's events and sense the step. Returns (the commands as
        applied, joint-limit violations, each copy's fired events) as the per-copy
        :meth:`ArmSystem.advance` does."""
        cs, off = self.copies, self.offsets
        n, m = u.shape
        dq = np.empty((n, m))
        violation = np.empty(n, dtype=bool)
        dt = cs[0].scenario.dt
        if self._kinematic:  # one integration over every arm; each world takes its pose when asked (_world_pose)
            q = np.empty((n, m))
            kernels.integrate(self.q, np.asarray(u, dtype=float), dt, self.lower, self.upper, q, dq, violation)
            self.q, self.dq = q, dq
            for own in cs:
                own.steps += 1
                own.t = own.steps * dt
            self.steps += 1
            for k in self.distances.moving:
                cs[k].world.move_obstacles(cs[k].t)
        else:
            for k, own in enumerate(cs):
                lo, hi = off[k], off[k + 1]
                own.t = (own.steps + 1) * dt
                w = own.world
                violation[lo:hi] = w.apply(u[lo:hi], own.t)
                dq[lo:hi] = w.dq if own.scenario.physics == "kinematic" else u[lo:hi]
                own.steps += 1
            self.q = np.concatenate([c.world.q for c in cs])
            self.dq = np.concatenate([c.world.dq for c in cs])
            self.steps += 1
        fired = [()] * len(cs)
        for k in self._eventful:
            fired[k] = cs[k].schedule.fire(cs[k].steps)
        if any(fired):
            for own, f in zip(cs, fired):
                if f:
                    own.rebuild_tables()
            self._tables()
        self._observe(rngs)
        for k in self._dynamic:
            lo, hi = off[k], off[k + 1]
            kernels.outside_limits(self.snapshot.true.q[lo:hi], self.lower, self.upper, TOL, violation[lo:hi])
        return dq, violation, fired

    def _observe(self, rngs) -> None:
        """This step's snapshot of every copy (the per-copy ``ArmSystem.observe("step")``)."""
        cs, off, n = self.copies, self.offsets, self.num_arms
        prev = self.snapshot
        dqs = self.dq
        true = compute_state(self.robot.chain, self.bases, self.q, dqs)
        measured = true
        noisy = self._noisy
        if any(noisy):
            qn, dqn = self.q.copy(), dqs.copy()
            for k, own in enumerate(cs):
                if noisy[k]:
                    lo, hi, sigma, dt = off[k], off[k + 1], own.scenario.dynamics.sensor_noise, own.scenario.dt
                    qn[lo:hi] = self.q[lo:hi] + rngs[k].normal(0.0, sigma, (hi - lo, self.q.shape[1]))
                    dqn[lo:hi] = dqs[lo:hi] + rngs[k].normal(0.0, sigma / dt, (hi - lo, self.q.shape[1]))
            measured = compute_state(self.robot.chain, self.bases, qn, dqn)
        # each copy's closest points, asked of its own world
        prox, near = self.distances.closest(true, self.scenario.gains.d_influence, self._world_pose)
        min_distance = self.distances.min_distance(prox, near)
        # each copy's reference at its own time, per arm
        steps = self.steps
        if self._one_reference and (steps == steps[0]).all():  # copies in step on one reference: one evaluation
            r, v = cs[0].reference(cs[0].t)
            r_d, v_d = np.empty((n, 3)), np.empty((n, 3))  # (filled: np.broadcast_to costs more than the copy here)
            r_d[:], v_d[:] = r, v
            r_c, v_c = r_d[: len(cs)], v_d[: len(cs)]  # (one row per copy: the first rows hold the same)
        else:
            found: dict = {}
            refs = []
            for own, g in zip(cs, self._ref_group):
                key = (g, own.steps)
                hit = found.get(key)
                if hit is None:
                    hit = found[key] = own.reference(own.t)
                refs.append(hit)
            r_c = np.array([r for r, _ in refs])
            v_c = np.array([v for _, v in refs])
            r_d, v_d = r_c[self.copy_of], v_c[self.copy_of]
        delta, error = np.empty((n, 3)), np.empty(n)
        rewards.tracking(true.ee, self.formation, r_d, delta, error)
        measured_delta = delta
        if measured is not true:
            measured_delta = np.where(np.repeat(noisy, self.sizes)[:, None], measured.ee - self.formation, delta)
        # the reference observer: one pass over every arm in the ideal channel's form, then the copies
        # whose last step was another's (or that relay) from their own channel
        s = self.scenario
        accel = (v_d - prev.reference_velocity) / s.dt
        active = self._active
        est = observer.advance(prev.estimate, prev.received_estimate, self.slots, None, self.slot_mask, s.observer.gain, s.dt,
                               self.informed, active, measured_delta, r_d, v_d, accel)
        # copies whose estimates their own channel makes: it held late messages, or it relays
        slow = self.messages.own_estimates()
        views = {k: self.view(k) for k in slow}
        rate = None
        wants = self.messages.wants
        if any(wants):
            rate = (measured_delta - prev.measured_delta) / s.dt
        for k in slow:
            own, lo, hi = cs[k], off[k], off[k + 1]
            e, relay = own.channel.estimates("step", views[k], s.observer.gain, s.dt, own.informed, own.schedule.active,
                                             measured_delta[lo:hi], r_c[k], v_c[k], own.schedule.link, own.steps)
            if relay is not None:
                raise CoopMarlError("a VectorSystem does not carry the relay's messages (qp_aware and qp_event on a channel "
                                    "that can make messages late); step those copies as their own systems")
            est[lo:hi] = e
        message = np.concatenate([measured_delta, est.reshape(n, 9)], axis=1)
        # the channel: the ideal one's steps at once, the others' copy by copy
        tx = self.messages.transmit(cs, message, rate, self.steps, active, self.degree, self.slots, self.no_age, set(views), rngs)
        self._parts = tx.parts
        if rate is not None and not all(wants):
            rate = np.where(np.repeat(wants, self.sizes)[:, None], rate, 0.0)
        self.snapshot = Snapshot(
            t=cs[0].t, true=true, measured=measured, delta=delta, measured_delta=measured_delta, received=tx.broadcast[:, :3],
            reference=r_d, reference_velocity=v_d, tracking_error=error, proximity=self.distances.joined(prox) if near else prox[0],
            min_distance=min_distance, estimate=est, received_estimate=tx.broadcast[:, 3:].reshape(n, 3, 3), rows=tx.rows,
            row_of=tx.row_of, row_ages=tx.row_ages, age=tx.age, sent=tx.sent, link_messages=tx.link_messages, delta_rate=rate,
            relay=None, message_bytes=MESSAGE_BYTES, collided=tx.collided,
        )
        self._proximities = prox
        self._views = [None] * len(cs)

    # --- what the step gives -----------------------------------------------------------------------
    def observations(self) -> np.ndarray:
        """(N, obs_dim) float32: every arm's observation row (each copy's as its system makes it)."""
        return observation.rows(self._template, self.obs_layout, self.obs_offsets, self.snapshot, self, self.lower, self.upper,
                                self.scenario.gains.d_influence, self.talk_rows if self.send else None)

    def talk_rows(self) -> np.ndarray:
        """Every copy's :meth:`ArmSystem.talk_rows`, in the system's rows."""
        self.sync_copies()
        return np.concatenate([c.talk_rows() for c in self.copies])

    def rewards(self, u, joint_violation, vel_violation, live: np.ndarray) -> np.ndarray:
        """Every arm's reward as its copy's system gives it (its :class:`~coop_marl.task.rewards.Reward`:
        the kernel over every arm at once where the copies share its weights, then each pooled
        copy's price of messages and team mean over its own arms)."""
        snap, cs, off = self.snapshot, self.copies, self.offsets
        r = np.empty(len(u))
        d_safe = self.scenario.gains.d_safe
        if self._one_weighting:
            cs[0].reward.per_arm(snap.tracking_error, snap.true.manipulability, u, joint_violation, vel_violation,
                                 snap.min_distance, d_safe, r)
        else:
            for k, own in enumerate(cs):
                lo, hi = off[k], off[k + 1]
                own.reward.per_arm(snap.tracking_error[lo:hi], snap.true.manipulability[lo:hi], u[lo:hi], joint_violation[lo:hi],
                                   vel_violation[lo:hi], snap.min_distance[lo:hi], d_safe, r[lo:hi])
        for k in self._pooled:
            lo, hi = off[k], off[k + 1]
            cs[k].reward.pool(r[lo:hi], snap.sent[lo:hi], live[lo:hi])
        return r

    # --- the interface of the batched passes --------------------------------------------------------
    def step_memo(self) -> dict:
        if self._memo_of is not self.snapshot:
            self._memo_of, self._memo = self.snapshot, {}
        return self._memo

    def heard_tables(self, centralised: bool = False):
        if centralised:
            raise CoopMarlError("a VectorSystem has no centralised view (qp_central): step its copies as their own systems")
        snap = self.snapshot
        return snap.rows, snap.row_of, self.slot_mask, snap.age, self.informed

    def close(self) -> None:
        for c in self.copies:
            c.close()
