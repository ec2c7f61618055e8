"""The PyBullet world of one env: its arms, the ground plane, the obstacles, closest points
between them, rendering.

One :class:`~pybullet_utils.bullet_client.BulletClient` per world, so that several envs in
one process never share state; bodies are looked up by name (``"arm_3"``, ``"obstacle_0"``).
Where the arms are stepped is :class:`~coop_marl.sim.world.clients.PhysicsClients`' concern
(this client alone, or several in dynamic mode); distances are asked of the client that steps an
arm, and the world's own client receives the arms only when rendering, :meth:`World.link_frames`,
:attr:`World.client_id` or a distance between arms of two clients needs them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from ...errors import WorldError
from ...specs import DynamicsSpec, ObstacleSpec
from .. import kernels
from ..paths import obstacle_motion
from ..robots import RobotSpec
from .bullet import BulletClient, client_id, load_arm, matrix_to_quaternion, new_client, obstacle_body, pybullet
from .clients import DEFAULT_ARMS_PER_WORLD, PhysicsClients
from .distances import BroadPhase, Proximity, closest_points
from .shared import SHARED_FROM, SharedArms

__all__ = ["Proximity", "World"]

_ARM_COLORS = (
    (0.90, 0.45, 0.10, 1.0),
    (0.15, 0.45, 0.85, 1.0),
    (0.20, 0.70, 0.30, 1.0),
    (0.75, 0.25, 0.70, 1.0),
    (0.85, 0.75, 0.15, 1.0),
    (0.20, 0.75, 0.75, 1.0),
    (0.55, 0.35, 0.20, 1.0),
    (0.50, 0.50, 0.50, 1.0),
)


class World:
    """N copies of one robot, a ground plane and obstacles in a private PyBullet client.

    Args:
        robot: the robot model of every arm.
        bases: (N, 4, 4) root-link poses [m].
        obstacles: sphere and box obstacles (static or moving).
        physics: ``"kinematic"`` (θ ← θ + u·dt) or ``"dynamic"`` (velocity motors).
        dt: control period [s].
        dynamics: sub-steps, gravity and model-mismatch options of dynamic mode.
        gui: open the PyBullet GUI instead of a headless ``DIRECT`` client.
        arms_per_world: dynamic mode: step groups of arms that cannot touch each other in
            separate PyBullet clients of at most this many arms (0: one client;
            :class:`~coop_marl.sim.world.clients.PhysicsClients`). With one group, or at most
            this many arms, or the GUI, the world's own client steps every arm.
    """

    def __init__(
        self,
        robot: RobotSpec,
        bases: np.ndarray,
        obstacles: Sequence[ObstacleSpec] = (),
        physics: Literal["kinematic", "dynamic"] = "kinematic",
        dt: float = 0.02,
        dynamics: DynamicsSpec = DynamicsSpec(),
        gui: bool = False,
        arms_per_world: int = DEFAULT_ARMS_PER_WORLD,
    ):
        self.robot = robot
        self.physics = physics
        self.dt = float(dt)
        self.dynamics = dynamics
        self.num_arms = len(bases)
        self.bases = np.array(bases, dtype=float)
        #: the broad phase of the closest points (base positions, obstacle extents, pair buffers)
        self.broad_phase = BroadPhase(self.bases, robot.link_radius)
        self.obstacle_specs = tuple(obstacles)
        self._client = c = new_client(gui)
        self._closed = False
        self._gui = gui
        self._inertia: tuple | None = None  # every arm's base inertial frame (one robot: one frame), read when first moved
        c.configureDebugVisualizer(c.COV_ENABLE_GUI, 0) if gui else None
        self._bodies: dict[str, int] = {"plane": c.loadURDF("plane.urdf")}
        # dynamic mode: arms that cannot touch each other may be stepped in separate clients
        # (the GUI shows the main client, so there it steps them all)
        self.clients = PhysicsClients(robot, self.bases, self.obstacle_specs, physics, gui, arms_per_world)
        #: many arms in kinematic mode: their collision shapes shared (None: a URDF per arm)
        self._shared = SharedArms(c, robot.urdf_path) if physics == "kinematic" and not gui and self.num_arms >= SHARED_FROM else None
        #: several clients step the arms; the main one receives them only when asked (:meth:`sync`)
        self._split = self.clients.split
        self._arm_ids: list[int] = []  # each arm's body in the main client (-1: not made yet)
        self._unmade = 0  # how many of them (arms over shared shapes are made on first need)
        self.obstacle_ids: list[int] = []
        if self._split:
            self._init_joint_tables(*self.clients.first_arm)
        elif self._shared is not None:  # each arm's body made when something first needs it (:meth:`sync`)
            self._arm_ids[:] = [-1] * self.num_arms
            self._unmade = self.num_arms
            self._init_joint_tables(c, None)
            self.clients.adopt(c, self._arm_ids, self.obstacle_ids)
        else:
            self._load_arms()
            self._init_joint_tables(c, self._arm_ids[0])
            self.clients.adopt(c, self._arm_ids, self.obstacle_ids)
        if not self._unmade:
            self.clients.hold_fixed_joints(self._fixed_joints)
        self._make_obstacles()
        self._markers: dict[str, int] = {}

        m = robot.dof
        self._lower, self._upper = robot.lower_array, robot.upper_array
        self.q = np.zeros((self.num_arms, m))
        self.dq = np.zeros((self.num_arms, m))
        self._command = np.zeros((self.num_arms, m))  # lagged motor command (dynamic mode)
        self.clients.finish(self.num_arms)
        if physics == "dynamic":
            self.clients.configure_dynamics(dynamics, self.dt, self.joint_indices, self._fixed_joints, self._tool_link)
        # Cached bound calls for the hot path (BulletClient builds a partial on every access).
        self._reset_joints = c.resetJointStatesMultiDof
        self._closest = c.getClosestPoints
        self._velocity_control = c.VELOCITY_CONTROL
        self._forces = list(robot.force_limits)
        n = self.num_arms
        #: move an arm in the main client only when something needs its pose (see :meth:`sync`):
        #: kinematic mode, or a dynamic world split over clients
        self.lazy_sync = (physics == "kinematic" or self._split) and not gui
        self._stale = np.zeros(n, dtype=bool)  # arms whose main-client pose lags self.q
        self._saved: dict[int, list[int]] = {}  # split: a save's key → the physics worlds' state ids

    def _make_obstacles(self) -> None:
        """The bodies of :attr:`obstacle_specs` in the main client where they start, and their tables."""
        c = self._client
        for k, ob in enumerate(self.obstacle_specs):
            body = obstacle_body(c, ob, visual=True)
            self._bodies[f"obstacle_{k}"] = body
            self.obstacle_ids.append(body)
        self.broad_phase.obstacles(self.obstacle_specs)
        self.obstacle_position = np.array([ob.position for ob in self.obstacle_specs], dtype=float).reshape(-1, 3)
        self.obstacle_velocity = np.zeros_like(self.obstacle_position)
        self._moving = any(ob.motion != "static" for ob in self.obstacle_specs)

    @property
    def moving(self) -> bool:
        """Whether any obstacle moves (then :meth:`move_obstacles` has work at every step)."""
        return self._moving

    def can_relayout(self, robot: RobotSpec, num_arms: int, physics: str) -> bool:
        """Whether :meth:`relayout` can make this world one of ``num_arms`` arms of ``robot`` in
        ``physics`` mode: a kinematic world of the same robot and arm count, headless, open."""
        return (not self._closed and physics == "kinematic" and self.physics == "kinematic" and not self._split
                and self.robot == robot and self.num_arms == num_arms and not self._gui)

    def relayout(self, bases: np.ndarray, obstacles: Sequence[ObstacleSpec], dt: float) -> None:
        """The world of another draw of the same arms without building them again: every arm's
        root link moved to ``bases`` (N, 4, 4), the obstacles made anew, the control period
        ``dt``; reset it before stepping. PyBullet places a body by its base's centre of mass: a
        moved arm's is computed in double precision from the root pose, where ``loadURDF`` puts a
        freshly loaded arm's in single (2e-8 m off, measured), so the two agree to 1e-6 m in
        link frames and closest points (``tests/sim/test_world.py``); a kinematic world only
        (:meth:`can_relayout`)."""
        if not self.can_relayout(self.robot, len(bases), "kinematic"):
            raise WorldError(f"relayout() moves the {self.num_arms} arms of an open, headless kinematic world; this world "
                             f"({self.physics}, {self.num_arms} arms{', closed' if self._closed else ''}) is built anew instead")
        c = self._client
        self.bases = np.array(bases, dtype=float)
        self.broad_phase.relayout(self.bases)
        for i, body in enumerate(self._arm_ids):
            if body < 0:  # not made yet: made at its new base when first needed
                continue
            inertial = self._base_inertia(body)
            T = self.bases[i]
            pos, orn = c.multiplyTransforms(T[:3, 3].tolist(), matrix_to_quaternion(T[:3, :3]), *inertial)
            c.resetBasePositionAndOrientation(body, pos, orn)
        # (PyBullet keeps a removed body's shapes: some 4 kB per obstacle and relayout stay, measured over 2,000)
        for k, body in enumerate(self.obstacle_ids):
            c.removeBody(body)
            del self._bodies[f"obstacle_{k}"]
        self.obstacle_ids.clear()  # (the list the clients hold too)
        self.obstacle_specs = tuple(obstacles)
        self._make_obstacles()
        self.dt = float(dt)
        self._stale[:] = True

    def _base_inertia(self, body: int) -> tuple:
        """The base's inertial frame in its link frame (position, quaternion), as PyBullet holds it."""
        found = self._inertia
        if found is None:
            info = self._client.getDynamicsInfo(body, -1)
            found = self._inertia = (info[3], info[4])
        return found

    @property
    def arm_ids(self) -> list[int]:
        """Every arm's body id in the world's own PyBullet client (a split world's: those it has
        received so far, see :meth:`sync`). Arms over shared shapes are made when first needed;
        reading this makes every one that is not yet."""
        if self._unmade:
            self._make(range(self.num_arms))
        return self._arm_ids

    @property
    def bodies(self) -> dict[str, int]:
        """Body ids by name: ``plane``, ``arm_{i}``, ``obstacle_{k}`` (every arm made, as :attr:`arm_ids`)."""
        if self._unmade:
            self._make(range(self.num_arms))
        return self._bodies

    @property
    def made_arms(self) -> int:
        """How many arms have a body in the world's own client (all but those over shared shapes
        that nothing has needed yet)."""
        return self.num_arms - self._unmade if not self._split else len(self._arm_ids)

    def _make(self, arms) -> None:
        """Make the bodies of those of ``arms`` that have none yet (arms over shared shapes), at
        their bases with the held joints where the robot holds them; their poses come with the
        next :meth:`sync` of them."""
        ids, shared, c = self._arm_ids, self._shared, self._client
        for i in arms:
            if ids[i] >= 0:
                continue
            T = self.bases[i]
            ids[i] = body = shared.load(T[:3, 3].tolist(), matrix_to_quaternion(T[:3, :3]))
            self._bodies[f"arm_{i}"] = body
            for j, v in self._fixed_joints.items():
                c.resetJointState(body, j, v)
            self._stale[i] = True
            self._unmade -= 1

    @property
    def bullet(self) -> BulletClient:
        """The world's own PyBullet client (for measurements; :attr:`client_id` for queries of your own)."""
        return self._client

    # --- construction helpers -------------------------------------------------------------
    def _load_arms(self) -> None:
        """Load every arm's URDF into the main client, in its colour (a split world: on first need).
        From :data:`~coop_marl.sim.world.shared.SHARED_FROM` arms on in kinematic mode the arms
        are made over shared collision shapes, without visuals, each when first needed
        (:meth:`_make`, :mod:`coop_marl.sim.world.shared`)."""
        c = self._client
        for i, T in enumerate(self.bases):
            body = load_arm(c, self.robot, T)
            self._bodies[f"arm_{i}"] = body
            self._arm_ids.append(body)
            color = _ARM_COLORS[i % len(_ARM_COLORS)]
            for link in range(-1, c.getNumJoints(body)):
                c.changeVisualShape(body, link, rgbaColor=color)
        if self._split:
            for body in self._arm_ids:
                for j, v in self._fixed_joints.items():
                    c.resetJointState(body, j, v)
            self._stale[:] = True

    def _init_joint_tables(self, c: BulletClient, body: int | None) -> None:
        """The joint and link tables from an arm ``body`` in ``c`` (None: from the shared shapes' URDF)."""
        robot = self.robot
        shared = self._shared if c is self._client else None
        names = shared.joint_names if shared else [c.getJointInfo(body, j)[1].decode() for j in range(c.getNumJoints(body))]
        try:
            self.joint_indices = [names.index(n) for n in robot.joint_names]
        except ValueError as e:
            raise WorldError(f"robot {robot.name!r}: {e}; URDF joints are {names}") from None
        self._fixed_joints = {names.index(n): v for n, v in robot.fixed_joints.items()}
        # How many controlled joints move each link (index -1 is the base: none).
        parents = shared.parent_indices if shared else [c.getJointInfo(body, j)[16] for j in range(len(names))]
        controlled = set(self.joint_indices)
        counts = {}
        for link in range(len(names)):
            n, j = 0, link
            while j >= 0:
                n += j in controlled
                j = parents[j]
            counts[link] = n
        self._joints_moving_link = np.array([0] + [counts[j] for j in range(len(names))])
        link_names = shared.link_names if shared else [c.getJointInfo(body, j)[12].decode() for j in range(len(names))]
        self._tool_link = link_names.index(robot.tool_link) if robot.tool_link in link_names else -1

    # --- state ------------------------------------------------------------------------------
    def check_open(self) -> None:
        """Raise :class:`WorldError` if the world is closed."""
        if self._closed:
            raise WorldError("this world is closed; create a new env (close() frees the PyBullet client)")

    def reset(self, q: np.ndarray, t: float = 0.0) -> None:
        """Place every arm at joint angles ``q`` (N, m) [rad] at rest, obstacles at time ``t``."""
        self.check_open()
        self.set_joint_state(q, np.zeros_like(q))
        self._command = np.zeros_like(self.q)
        self.move_obstacles(t)

    def set_joint_state(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Overwrite joint angles (N, m) [rad] and velocities [rad/s] of every arm."""
        self.check_open()
        self.q, self.dq = np.array(q, dtype=float), np.array(dq, dtype=float)
        if self._shared is not None:  # arms over shared shapes (kinematic): poses reach PyBullet in sync
            self._stale[:] = True
            if not self.lazy_sync:
                self.sync()
            return
        self.clients.set_joint_state(self.q.tolist(), self.dq.tolist(), self.joint_indices)  # (without a split: the main client)
        self._stale[:] = self._split  # a split world's main client catches up on demand
        if self._split and not self.lazy_sync:
            self.sync()

    def hold_joint_state(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Hold the views ``q``, ``dq`` (N, m) [rad], [rad/s] of a joint state integrated elsewhere
        (a vector system's rows of this world's arms): the arms' PyBullet poses follow when asked
        (:meth:`sync`), as after :meth:`apply` in kinematic mode."""
        self.q, self.dq = q, dq
        self._stale.fill(True)

    @property
    def command(self) -> np.ndarray:
        """(N, m) [rad/s] the motors' lagged command (dynamic mode; zeros otherwise)."""
        return self._command

    @property
    def link_joint_counts(self) -> np.ndarray:
        """How many controlled joints move each PyBullet link, at ``link + 1`` (0: the base)."""
        return self._joints_moving_link

    def pose_for_query(self, arms) -> None:
        """Bring the poses of ``arms`` up to :attr:`q` before a closest-point query asks PyBullet
        about them (the main client's; a split world's clients hold their own)."""
        if not self._split and (self._stale.any() or self._unmade):  # (an arm not made yet gets its body)
            self.sync(arms)

    def closest_to_obstacle(self, i: int, k: int, influence: float) -> list:
        """PyBullet's closest points between arm i and obstacle k within ``influence`` [m], asked of
        the client that steps the arm."""
        if not self._split:
            return self._closest(self._arm_ids[i], self.obstacle_ids[k], influence)
        return self.clients.closest_to_obstacle(i, k, influence)

    def closest_between(self, i: int, j: int, influence: float) -> list:
        """PyBullet's closest points between arms i and j within ``influence`` [m] (arms of two
        clients: asked of the main one, which receives both)."""
        if self._split:
            found = self.clients.closest_between(i, j, influence)
            if found is not None:
                return found
            self.sync([i, j])
        return self._closest(self._arm_ids[i], self._arm_ids[j], influence)

    def sync(self, arms=None) -> None:
        """Bring the PyBullet poses of ``arms`` (default: all) up to :attr:`q`.

        In kinematic mode with :attr:`lazy_sync` a step only updates ``q``; an arm's pose
        reaches PyBullet when a closest-point query involves it (its padded box is within the
        influence distance of an obstacle or another arm), and every arm's before rendering or
        saving state. PyBullet's answers are the same as with every arm moved every step (a
        test compares whole episodes bit for bit). Reading :attr:`client_id` to query PyBullet
        yourself syncs every arm and turns lazy syncing off.

        A dynamic world split over several clients asks the clients that step the arms for
        distances; its main client receives every arm (poses and velocities; no contacts) when
        rendering, :meth:`link_frames`, :attr:`client_id` or a distance between arms of two
        clients first needs them.
        """
        if self._split and not self._arm_ids:
            self._load_arms()
        if self._unmade:  # arms over shared shapes get their bodies when first needed
            self._make(range(self.num_arms) if arms is None else arms)
        stale = np.flatnonzero(self._stale) if arms is None else [i for i in arms if self._stale[i]]
        if self.physics == "dynamic":  # the copy of a world stepped elsewhere: velocities too
            for i in stale:
                self._reset_joints(self._arm_ids[i], self.joint_indices, [[v] for v in self.q[i].tolist()],
                                   [[v] for v in self.dq[i].tolist()])
        else:
            for i in stale:
                self._reset_joints(self._arm_ids[i], self.joint_indices, [[v] for v in self.q[i].tolist()])
        self._stale[stale] = False

    def move_obstacles(self, t: float) -> None:
        """Put every obstacle where its path says at time ``t`` [s]."""
        reset = self._client.resetBasePositionAndOrientation
        for k, ob in enumerate(self.obstacle_specs):
            if ob.motion == "static":  # where it was made, at rest
                continue
            p, v = obstacle_motion(ob, t)
            self.obstacle_position[k], self.obstacle_velocity[k] = p, v
            reset(self.obstacle_ids[k], p.tolist(), (0, 0, 0, 1))
            self.clients.move_obstacle(k, p.tolist())

    def apply(self, u: np.ndarray, t_next: float) -> np.ndarray:
        """Advance one control period under joint-velocity commands ``u`` (N, m) [rad/s].

        Kinematic mode integrates θ ← θ + u·dt exactly, except that a joint reaching its
        angle limit stops there (a mechanical end stop); dynamic mode drives velocity motors
        with the robot's force limits for ``substeps`` physics steps (PyBullet enforces the
        URDF limits). Obstacles move to ``t_next`` first.

        Returns:
            (N,) bool: arms with a joint that hit an end stop this step (kinematic mode; all
            False in dynamic mode).
        """
        self.check_open()
        if self._moving:
            self.move_obstacles(t_next)
        if self.physics == "kinematic":
            q, dq, stopped = np.empty_like(self.q), np.empty_like(self.q), np.empty(len(self.q), dtype=bool)
            kernels.integrate(self.q, np.asarray(u, dtype=float), self.dt, self._lower, self._upper, q, dq, stopped)
            self.q, self.dq = q, dq
            # Only poses matter without stepSimulation; the velocities live in self.dq.
            self._stale.fill(True)
            if not self.lazy_sync:
                self.sync()
            return stopped
        d, mode, joints, forces = self.dynamics, self._velocity_control, self.joint_indices, self._forces
        sub_dt = self.dt / d.substeps
        for sub in range(d.substeps):
            if d.actuator_lag > 0:  # first-order lag: the motor target moves towards u
                self._command = self._command + (sub_dt / (d.actuator_lag + sub_dt)) * (u - self._command)
            elif sub == 0:
                self._command = np.asarray(u, dtype=float)
            if d.actuator_lag > 0 or sub == 0:
                self.clients.drive(self._command.tolist(), joints, mode, forces)
            self.clients.step()
        self.read_joint_state()
        if self._split:
            self._stale.fill(True)
            if not self.lazy_sync:
                self.sync()
        return np.zeros(len(self.q), dtype=bool)

    def read_joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities (N, m) of all arms, read from PyBullet in one pass."""
        self.check_open()
        self.q, self.dq = self.clients.read(self.joint_indices, (self.num_arms, len(self.joint_indices)))
        return self.q, self.dq

    def link_frames(self, arm: int, links: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World positions (L, 3) and quaternions (L, 4) of an arm's URDF link frames, from
        PyBullet's own forward kinematics (single precision; for checks and debugging)."""
        self.check_open()
        self.sync([arm])
        links = list(self.joint_indices if links is None else links)
        states = self._client.getLinkStates(self._arm_ids[arm], links, computeForwardKinematics=1)
        return np.array([s[4] for s in states]), np.array([s[5] for s in states])

    @property
    def tool_link(self) -> int:
        """PyBullet link index of the robot's tool link."""
        return self._tool_link

    def joints_moving_link(self, link: int) -> int:
        """How many controlled joints (from the base) move PyBullet link ``link`` (-1: base)."""
        return int(self._joints_moving_link[link + 1])

    def save(self) -> int:
        """Save PyBullet's state in memory (positions, velocities, contacts); returns its id."""
        self.check_open()
        if self._split:  # the state lives in the clients that step the arms
            key = len(self._saved)
            self._saved[key] = self.clients.save()
            return key
        self.sync()
        return self._client.saveState()

    def restore(self, state_id: int, q: np.ndarray, dq: np.ndarray, command: np.ndarray) -> None:
        """Restore a :meth:`save` and the world's own joint state and lagged motor command."""
        self.check_open()
        if self._split:
            self.clients.restore(self._saved[state_id])
        else:
            self._client.restoreState(stateId=state_id)
        self.q, self.dq, self._command = q.copy(), dq.copy(), command.copy()
        self._stale[:] = self._split  # (saved in sync: save() syncs first)
        if self._split and not self.lazy_sync:
            self.sync()

    # --- distances --------------------------------------------------------------------------
    def proximity(self, origins: np.ndarray, tools: np.ndarray, influence: float) -> Proximity:
        """Closest points between arm links and obstacles, and between arms, within ``influence`` [m]
        (:func:`~coop_marl.sim.world.distances.closest_points`)."""
        self.check_open()
        return closest_points(self, origins, tools, influence)

    # --- rendering --------------------------------------------------------------------------
    def set_marker(self, name: str, position, radius: float = 0.02, rgba=(1.0, 0.1, 0.1, 0.9)) -> None:
        """Show a visual-only sphere (no collision shape) named ``name`` at ``position`` [m]."""
        self.check_open()
        c = self._client
        if name not in self._markers:
            vis = c.createVisualShape(c.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba))
            self._markers[name] = c.createMultiBody(0.0, -1, vis, basePosition=list(position))
        else:
            c.resetBasePositionAndOrientation(self._markers[name], list(position), (0, 0, 0, 1))

    def render(self, width: int, height: int, target, distance: float, yaw: float, pitch: float) -> np.ndarray:
        """An (height, width, 3) uint8 image from the TinyRenderer (works headless). Arms over
        shared shapes have no visuals: the picture shows the ground, obstacles and markers, and
        makes no arm body that is not made yet."""
        self.check_open()
        self.sync(None if not self._unmade else [i for i, body in enumerate(self._arm_ids) if body >= 0])
        c = self._client
        view = c.computeViewMatrixFromYawPitchRoll(list(target), distance, yaw, pitch, 0.0, 2)
        proj = c.computeProjectionMatrixFOV(60.0, width / height, 0.05, 100.0)
        _, _, rgba, _, _ = c.getCameraImage(width, height, view, proj, renderer=c.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    # --- lifetime ---------------------------------------------------------------------------
    @property
    def client_id(self) -> int:
        """PyBullet's client id, for querying the world yourself: syncs every arm and turns
        :attr:`lazy_sync` off, so that what PyBullet holds is always the current pose."""
        self.sync()
        self.lazy_sync = False
        return client_id(self._client)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Disconnect the PyBullet client. Safe to call more than once."""
        if not self._closed:
            self._closed = True
            self.clients.close(self._client)
            try:
                self._client.disconnect()
            except pybullet.error:  # pragma: no cover - already gone
                pass

    def __del__(self):
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass
