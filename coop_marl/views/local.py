"""What each arm may know of a step, structured: its :class:`~coop_marl.views.records.LocalView`
(``env.local_view(agent)``, ``docs/environment.md``), the all-to-all listener's
(``centralised``) and the privileged ceiling row's, built from a system's snapshot once per step
and handed to every caller of that step."""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from ..sim.kinematics import point_jacobian
from .records import LocalView, ObstaclePoint, Snapshot

__all__ = ["LocalViews"]


class LocalViews:
    """The local views of an :class:`~coop_marl.system.ArmSystem`'s arms, kept for the step they
    were made at (views are immutable: the residual projection after the QP gets the QP's)."""

    def __init__(self, system):
        self.system = system
        self._views_of: Snapshot | None = None
        self._views: dict = {}
        self._zero_ages: dict = {}

    def tables_changed(self) -> None:
        """The neighbour tables in force changed (an event): the ideal channel's ages are made anew."""
        self._zero_ages = {}  # arm → its neighbours' ages on the ideal channel (all 0), made when first asked

    def view(self, i: int, names: list[str], centralised: bool = False) -> LocalView:
        """Arm i's local view (``names``: the agents' names by arm); the same object for every
        caller of one step (views are immutable: the residual projection after the QP gets the
        QP's)."""
        if self._views_of is not self.system.snapshot:
            self._views_of, self._views = self.system.snapshot, {}
            _freeze(self.system.snapshot)
        key = (i, centralised)
        if key not in self._views:
            self._views[key] = self.build(i, names, centralised)
        return self._views[key]

    def build(self, i: int, names: list[str], centralised: bool) -> LocalView:
        snap, s = self.system.snapshot, self.system.scenario
        meas = snap.measured
        informed = bool(self.system.rho[i]) or centralised
        prox = snap.proximity
        points = []
        for k in (np.flatnonzero(prox.arm == i) if len(prox) else ()):
            J = point_jacobian(meas.axes[i], meas.origins[i], prox.point[k], int(prox.joints[k]))
            points.append(ObstaclePoint(float(prox.distance[k]), prox.normal[k].copy(), J, prox.other_velocity[k].copy(),
                                        prox.point[k].copy(), prox.other[k]))
        # Views into this step's snapshot arrays, which are never written after creation.
        return LocalView(
            agent=names[i], q=meas.q[i], dq=meas.dq[i], ee_position=meas.ee[i], offset=self.system.offsets[i],
            delta=snap.measured_delta[i], jacobian=meas.jacobian[i], manipulability=float(meas.manipulability[i]),
            manipulability_gradient=meas.manipulability_gradient[i],
            **self._heard_by(i, names, centralised), reference_estimate=snap.estimate[i],
            rho=int(informed), reference=snap.reference if informed else None,
            reference_velocity=snap.reference_velocity if informed else None,
            joint_limits=(self.system.lower, self.system.upper), velocity_limits=self.system.vmax, obstacle_points=tuple(points), dt=s.dt,
            gains=s.gains, feedforward=s.reference.feedforward,
        )

    def privileged(self, i: int, names: list[str]) -> LocalView:
        """Arm i's view with what no arm can know (the ceiling row ``qp_privileged``): the true
        state (no sensor noise), the exact r_d, ṙ_d and r̈_d as its reference and its estimate
        (ρ_i = 1), and its current neighbours' true δ_j of this step, age 0, as an ideal channel
        would carry them whatever the scenario's. The same object for every caller of one step."""
        if self._views_of is not self.system.snapshot:
            self._views_of, self._views = self.system.snapshot, {}
            _freeze(self.system.snapshot)
        key = (i, "privileged")
        if key not in self._views:
            snap, true = self.system.snapshot, self.system.snapshot.true
            truth = np.stack([snap.reference, snap.reference_velocity, self.system.reference.acceleration(snap.t)])
            snap.delta.flags.writeable = truth.flags.writeable = False
            prox, points = snap.proximity, []
            for k in (np.flatnonzero(prox.arm == i) if len(prox) else ()):
                J = point_jacobian(true.axes[i], true.origins[i], prox.point[k], int(prox.joints[k]))
                points.append(ObstaclePoint(float(prox.distance[k]), prox.normal[k].copy(), J, prox.other_velocity[k].copy(),
                                            prox.point[k].copy(), prox.other[k]))
            nb = [names[j] for j in self.system.comm.neighbors[i]]
            self._views[key] = LocalView(
                agent=names[i], q=true.q[i], dq=true.dq[i], ee_position=true.ee[i], offset=self.system.offsets[i], delta=snap.delta[i],
                jacobian=true.jacobian[i], manipulability=float(true.manipulability[i]),
                manipulability_gradient=true.manipulability_gradient[i],
                neighbor_deltas=MappingProxyType({names[j]: snap.delta[j] for j in self.system.comm.neighbors[i]}),
                reference_estimate=truth, neighbor_estimates=MappingProxyType(dict.fromkeys(nb, truth)),
                neighbor_ages=MappingProxyType(dict.fromkeys(nb, 0)), rho=1, reference=snap.reference,
                reference_velocity=snap.reference_velocity, joint_limits=(self.system.lower, self.system.upper), velocity_limits=self.system.vmax,
                obstacle_points=tuple(points), dt=self.system.scenario.dt, gains=self.system.scenario.gains,
                feedforward=self.system.scenario.reference.feedforward,
            )
        return self._views[key]

    def _heard_by(self, i: int, names: list[str], centralised: bool) -> dict:
        """Arm i's neighbours' deltas, estimates and message ages [steps], by name (centralised:
        every other arm's, as an all-to-all listener hears them)."""
        snap = self.system.snapshot
        if centralised:
            heard = [j for j in range(self.system.scenario.num_arms) if j != i and self.system.schedule.active[j]]
            age = self.system.steps - max(0, self.system.steps - self.system.schedule.delay)
            return dict(neighbor_deltas=MappingProxyType({names[j]: snap.received[j] for j in heard}),
                        neighbor_estimates=MappingProxyType({names[j]: snap.received_estimate[j] for j in heard}),
                        neighbor_ages=MappingProxyType(dict.fromkeys((names[j] for j in heard), age)))
        nb = self.system.comm.neighbors[i]
        if snap.row_ages is None:  # the ideal channel: every neighbour's message of this step, age 0
            zero = self._zero_ages.get(i)
            if zero is None:
                zero = self._zero_ages[i] = MappingProxyType(dict.fromkeys((names[j] for j in nb), 0))
            return dict(neighbor_deltas=MappingProxyType({names[j]: snap.received[j] for j in nb}),
                        neighbor_estimates=MappingProxyType({names[j]: snap.received_estimate[j] for j in nb}),
                        neighbor_ages=zero)
        rows, index, ages = snap.rows, snap.row_of[i], snap.age[i]
        return dict(neighbor_deltas=MappingProxyType({names[j]: rows[index[k], :3] for k, j in enumerate(nb)}),
                    neighbor_estimates=MappingProxyType({names[j]: rows[index[k], 3:12].reshape(3, 3) for k, j in enumerate(nb)}),
                    neighbor_ages=MappingProxyType({names[j]: int(ages[k]) for k, j in enumerate(nb)}))


def _freeze(snap: Snapshot) -> None:
    """Make the snapshot arrays that local views hand out slices of read-only (done once per
    step, when the first view is asked for: a step nobody looks into costs nothing)."""
    for state in (snap.true,) if snap.measured is snap.true else (snap.true, snap.measured):
        for arr in (state.q, state.dq, state.ee, state.jacobian, state.manipulability_gradient, state.axes, state.origins):
            arr.flags.writeable = False
    for arr in (snap.measured_delta, snap.received, snap.estimate, snap.received_estimate, snap.reference, snap.reference_velocity,
                snap.rows, snap.age):
        arr.flags.writeable = False
