"""The PyBullet world: the only module of coop_marl that talks to PyBullet.

One :class:`~pybullet_utils.bullet_client.BulletClient` per world, so that several envs in
one process never share state; bodies are looked up by name (``"arm_3"``, ``"obstacle_0"``).

A dynamic world of many arms spread out is stepped in several PyBullet clients ("physics
worlds", ``arms_per_world`` arms at most, :data:`DEFAULT_ARMS_PER_WORLD` unless the scenario says), each holding groups of arms that cannot
touch an arm of another client (:func:`physics_groups`), with the ground plane and every
obstacle. Bullet's multibody island callback scans the sorted constraint list once per island,
so its step grows as islands × constraints (``scripts/physics_worlds.py`` measures the step per
arm against the arms per client; ``docs/performance.md`` has the figures). Distances
are asked of those clients too; the main client receives the arms only when rendering,
:meth:`World.link_frames`, :attr:`World.client_id` or a distance between arms of two clients
needs them.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from ..errors import WorldError
from ..specs import DynamicsSpec, ObstacleSpec
from . import kernels
from .paths import obstacle_motion
from .robots import RobotSpec


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Keep PyBullet's C-level banner ("pybullet build time …") and its ``argv[0]=`` line per
    connection off stdout, which belongs to the command that uses the package."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (some notebooks)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
            _LIBC.fflush(None)  # C stdio buffers what PyBullet printed: flush it into devnull
    finally:
        os.dup2(saved, fd)
        os.close(saved)


_LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")


with _quiet_stdout():
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient

__all__ = ["DEFAULT_ARMS_PER_WORLD", "Proximity", "World", "display_available", "interaction_radius", "physics_groups"]

#: Dynamic mode: the most arms one PyBullet client steps when the arms fall into groups that
#: cannot touch each other (a larger group keeps a client of its own); 0 steps every arm in one
#: client. The default of ``World(arms_per_world=)`` and of the scenario key ``arms_per_world``.
#: Separate clients change the order in which Bullet's solver visits constraints, not the model.
DEFAULT_ARMS_PER_WORLD = 16
#: Extra distance [m] two arms' reach spheres must keep apart to go into different physics
#: worlds (Bullet makes contacts within its 0.02 m breaking threshold; AABBs add margins).
_CONTACT_MARGIN = 0.1


def display_available() -> bool:
    """Whether PyBullet's GUI can open here: always on macOS and Windows, with an X or Wayland
    display elsewhere (PyBullet's GUI exits the whole process when it cannot connect)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))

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


@dataclass(slots=True, eq=False)
class Proximity:
    """Closest-point pairs within the influence distance: one row per (arm link, other body).

    ``K`` rows; world frame [m]. ``normal`` points from the other body to the arm point, so
    the distance grows when the arm point moves along it. ``joints`` is how many controlled
    joints (from the base) move that link; ``other_velocity`` [m/s] is the obstacle's
    velocity (zero for another arm, which is treated as momentarily still).
    """

    arm: np.ndarray  # (K,) int
    link: np.ndarray  # (K,) int, PyBullet link index on the arm (-1: base)
    joints: np.ndarray  # (K,) int
    other: tuple[str, ...]  # (K,) body names
    distance: np.ndarray  # (K,)
    normal: np.ndarray  # (K, 3)
    point: np.ndarray  # (K, 3)
    other_velocity: np.ndarray  # (K, 3)

    def __len__(self) -> int:
        return len(self.arm)

    def min_distance(self, num_arms: int) -> np.ndarray:
        """(N,) smallest distance [m] per arm; inf when nothing is within the influence distance
        (then a shared read-only array)."""
        if not len(self.arm):
            return _far(num_arms)
        out = np.full(num_arms, np.inf)
        kernels.min_at(out, self.arm, self.distance)
        return out


@dataclass(slots=True, eq=False)
class _Physics:
    """One PyBullet client stepping the arms ``arms`` (indices into the world's arms)."""

    client: BulletClient
    arms: list[int]
    arm_ids: list[int]  # their body ids in ``client``
    obstacle_ids: list[int]
    motors: object = None
    step: object = None
    get_joints: object = None
    reset_joints: object = None
    closest: object = None

    def __post_init__(self):
        # Bound calls for the hot path (BulletClient builds a partial on every access).
        c = self.client
        self.motors, self.step = c.setJointMotorControlArray, c.stepSimulation
        self.get_joints, self.reset_joints, self.closest = c.getJointStates, c.resetJointStatesMultiDof, c.getClosestPoints


def interaction_radius(robot: RobotSpec) -> float:
    """An upper bound [m] of the distance from an arm's root link origin to any point of its
    collision geometry, over every joint configuration.

    Each link's frame is at most the summed lengths of the URDF joint origins (and prismatic
    travel) on its path from the root away from the root origin; its geometry lies within the
    farthest corner of its PyBullet AABB from its frame (measured once, at the home pose).
    """
    root = ET.parse(robot.urdf_path).getroot()
    path_length = {}
    parent_of = {}
    for joint in root.iter("joint"):
        origin = joint.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) if origin is not None else np.zeros(3)
        travel = 0.0
        if joint.get("type") == "prismatic":
            limit = joint.find("limit")
            travel = max(abs(float(limit.get("lower", 0.0))), abs(float(limit.get("upper", 0.0)))) if limit is not None else np.inf
        parent_of[joint.find("child").get("link")] = (joint.find("parent").get("link"), float(np.linalg.norm(xyz)) + travel)

    def length(link: str) -> float:
        if link not in path_length:
            parent, step = parent_of.get(link, (None, 0.0))
            path_length[link] = step + (length(parent) if parent is not None else 0.0)
        return path_length[link]

    with _quiet_stdout():
        c = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        body = c.loadURDF(str(robot.urdf_path), useFixedBase=True, flags=c.URDF_USE_INERTIA_FROM_FILE)
        names = [c.getJointInfo(body, j)[1].decode() for j in range(c.getNumJoints(body))]
        for name, v in zip(robot.joint_names, robot.home):
            c.resetJointState(body, names.index(name), v)
        radius = 0.0
        for link in range(-1, c.getNumJoints(body)):
            if link < 0:
                frame, name = np.zeros(3), c.getBodyInfo(body)[0].decode()
            else:
                frame, name = np.array(c.getLinkState(body, link, computeForwardKinematics=1)[4]), c.getJointInfo(body, link)[12].decode()
            lo, hi = (np.array(v) for v in c.getAABB(body, link))
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            radius = max(radius, length(name) + float(np.linalg.norm(corners - frame, axis=1).max()))
    finally:
        c.disconnect()
    return radius


def physics_groups(bases: np.ndarray, radius: float, max_arms: int) -> list[list[int]]:
    """Arms (by index) split into groups that cannot touch each other: arms whose root origins
    are within 2·``radius`` + a contact margin share a group (transitively); whole groups are
    then packed in index order into lists of at most ``max_arms`` arms (one list when 0)."""
    n = len(bases)
    if max_arms <= 0 or n <= max_arms:
        return [list(range(n))]
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(cKDTree(bases[:, :3, 3]).query_pairs(2 * radius + _CONTACT_MARGIN))
    out: list[list[int]] = []
    for group in sorted((sorted(c) for c in nx.connected_components(graph)), key=lambda g: g[0]):
        if out and len(out[-1]) + len(group) <= max_arms:
            out[-1].extend(group)
        else:
            out.append(group)
    return [sorted(g) for g in out]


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
            separate PyBullet clients of at most this many arms (0: one client). With one
            group, or at most this many arms, or the GUI, the main client steps every arm.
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
        self._base_pos = np.ascontiguousarray(self.bases[:, :3, 3])
        self.obstacle_specs = tuple(obstacles)
        with _quiet_stdout():
            self._client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        self._closed = False
        c = self._client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.configureDebugVisualizer(c.COV_ENABLE_GUI, 0) if gui else None
        self.bodies: dict[str, int] = {"plane": c.loadURDF("plane.urdf")}
        # dynamic mode: arms that cannot touch each other may be stepped in separate clients
        # (the GUI shows the main client, so there it steps them all)
        most = arms_per_world
        if isinstance(most, bool) or not isinstance(most, (int, np.integer)) or most < 0:
            raise WorldError(f"arms_per_world = {most!r} must be a whole number >= 0 (0: every arm in one PyBullet client)")
        groups = [list(range(self.num_arms))]
        if physics == "dynamic" and not gui and 0 < most < self.num_arms:
            groups = physics_groups(self.bases, interaction_radius(robot), most)
        #: several clients step the arms; the main one receives them only when asked (:meth:`sync`)
        self._split = len(groups) > 1
        self.arm_ids: list[int] = []
        self.obstacle_ids: list[int] = []
        if self._split:
            self._physics = [self._physics_world(g) for g in groups]
            self._init_joint_tables(self._physics[0].client, self._physics[0].arm_ids[0])
            for w in self._physics:
                self._hold_fixed_joints(w.client, w.arm_ids)
        else:
            self._load_arms()
            self._init_joint_tables(c, self.arm_ids[0])
            self._hold_fixed_joints(c, self.arm_ids)
            self._physics = [_Physics(c, groups[0], self.arm_ids, self.obstacle_ids)]
        for k, ob in enumerate(self.obstacle_specs):
            body = _obstacle_body(c, ob, visual=True)
            self.bodies[f"obstacle_{k}"] = body
            self.obstacle_ids.append(body)
        self._obstacle_extent = np.array(
            [[ob.size[0]] * 3 if ob.shape == "sphere" else list(ob.size) for ob in self.obstacle_specs]
        ).reshape(-1, 3)
        self.obstacle_position = np.array([ob.position for ob in self.obstacle_specs], dtype=float).reshape(-1, 3)
        self.obstacle_velocity = np.zeros_like(self.obstacle_position)
        self._markers: dict[str, int] = {}
        self._moving = any(ob.motion != "static" for ob in self.obstacle_specs)

        m = robot.dof
        self._lower, self._upper = robot.lower_array, robot.upper_array
        self.q = np.zeros((self.num_arms, m))
        self.dq = np.zeros((self.num_arms, m))
        self._command = np.zeros((self.num_arms, m))  # lagged motor command (dynamic mode)
        #: the arms in the order the physics worlds read them (None: 0..N-1)
        order = [i for p in self._physics for i in p.arms]
        self._read_order = None if order == list(range(self.num_arms)) else np.array(order)
        #: arm i's physics world (an index into them) and its body there
        home = {i: (k, body) for k, p in enumerate(self._physics) for i, body in zip(p.arms, p.arm_ids)}
        self._home = [home[i] for i in range(self.num_arms)]
        if physics == "dynamic":
            for p in self._physics:
                p.client.setGravity(0, 0, dynamics.gravity)
                p.client.setTimeStep(self.dt / dynamics.substeps)
                self._configure_dynamics(p)
        # Cached bound calls for the hot path (BulletClient builds a partial on every access).
        self._reset_joints = c.resetJointStatesMultiDof
        self._closest = c.getClosestPoints
        self._velocity_control = c.VELOCITY_CONTROL
        self._forces = list(robot.force_limits)
        n = self.num_arms
        self._all_pairs = np.argwhere(np.triu(np.ones((n, n), dtype=bool), 1)) if n <= 16 else None
        #: move an arm in the main client only when something needs its pose (see :meth:`sync`):
        #: kinematic mode, or a dynamic world split over clients
        self.lazy_sync = (physics == "kinematic" or self._split) and not gui
        self._stale = np.zeros(n, dtype=bool)  # arms whose main-client pose lags self.q
        # the broad phase's output buffers (its pairs are copied out as lists every step)
        self._arm_pair_buf = np.empty((n * (n - 1) // 2, 2), dtype=np.int64)
        self._obstacle_pair_buf = np.empty((n * len(self.obstacle_specs), 2), dtype=np.int64)
        self._saved: dict[int, list[int]] = {}  # split: a save's key → the physics worlds' state ids

    # --- construction helpers -------------------------------------------------------------
    def _load_arms(self) -> None:
        """Load every arm into the main client, in its colour (a split world: on first need)."""
        c = self._client
        for i, T in enumerate(self.bases):
            body = _load_arm(c, self.robot, T)
            self.bodies[f"arm_{i}"] = body
            self.arm_ids.append(body)
            color = _ARM_COLORS[i % len(_ARM_COLORS)]
            for link in range(-1, c.getNumJoints(body)):
                c.changeVisualShape(body, link, rgbaColor=color)
        if self._split:
            self._hold_fixed_joints(c, self.arm_ids)
            self._stale[:] = True

    def _hold_fixed_joints(self, c: BulletClient, bodies: list[int]) -> None:
        """Put the uncontrolled joints (grippers) of ``bodies`` in client ``c`` where the robot holds them."""
        for body in bodies:
            for j, v in self._fixed_joints.items():
                c.resetJointState(body, j, v)

    def _init_joint_tables(self, c: BulletClient, body: int) -> None:
        robot = self.robot
        names = [c.getJointInfo(body, j)[1].decode() for j in range(c.getNumJoints(body))]
        try:
            self.joint_indices = [names.index(n) for n in robot.joint_names]
        except ValueError as e:
            raise WorldError(f"robot {robot.name!r}: {e}; URDF joints are {names}") from None
        self._fixed_joints = {names.index(n): v for n, v in robot.fixed_joints.items()}
        # How many controlled joints move each link (index -1 is the base: none).
        parents = [c.getJointInfo(body, j)[16] for j in range(len(names))]
        controlled = set(self.joint_indices)
        counts = {}
        for link in range(len(names)):
            n, j = 0, link
            while j >= 0:
                n += j in controlled
                j = parents[j]
            counts[link] = n
        self._joints_moving_link = np.array([0] + [counts[j] for j in range(len(names))])
        link_names = [c.getJointInfo(body, j)[12].decode() for j in range(len(names))]
        self._tool_link = link_names.index(robot.tool_link) if robot.tool_link in link_names else -1

    def _physics_world(self, arms: list[int]) -> _Physics:
        """A headless client with the plane, every obstacle and the arms ``arms``, for stepping."""
        with _quiet_stdout():
            c = BulletClient(connection_mode=pybullet.DIRECT)
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.loadURDF("plane.urdf")
        ids = [_load_arm(c, self.robot, self.bases[i], visual=False) for i in arms]
        obstacles = [_obstacle_body(c, ob, visual=False) for ob in self.obstacle_specs]
        return _Physics(c, list(arms), ids, obstacles)

    def _configure_dynamics(self, p: _Physics) -> None:
        c, d = p.client, self.dynamics
        for arm in p.arm_ids:
            for j in self.joint_indices:
                c.changeDynamics(arm, j, linearDamping=0.0, angularDamping=0.0, jointDamping=d.joint_friction)
            if d.payload > 0:
                mass = c.getDynamicsInfo(arm, self._tool_link)[0]
                c.changeDynamics(arm, self._tool_link, mass=mass + d.payload)
            for j, v in self._fixed_joints.items():
                c.setJointMotorControl2(arm, j, c.POSITION_CONTROL, targetPosition=v, force=100.0)

    # --- state ------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise WorldError("this world is closed; create a new env (close() frees the PyBullet client)")

    def reset(self, q: np.ndarray, t: float = 0.0) -> None:
        """Place every arm at joint angles ``q`` (N, m) [rad] at rest, obstacles at time ``t``."""
        self._check_open()
        self.set_joint_state(q, np.zeros_like(q))
        self._command = np.zeros_like(self.q)
        self.move_obstacles(t)

    def set_joint_state(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Overwrite joint angles (N, m) [rad] and velocities [rad/s] of every arm."""
        self._check_open()
        self.q, self.dq = np.array(q, dtype=float), np.array(dq, dtype=float)
        qs, dqs = self.q.tolist(), self.dq.tolist()
        for p in self._physics:  # (without a split: the main client)
            for i, arm in zip(p.arms, p.arm_ids):
                p.reset_joints(arm, self.joint_indices, [[v] for v in qs[i]], [[v] for v in dqs[i]])
        self._stale[:] = self._split  # a split world's main client catches up on demand
        if self._split and not self.lazy_sync:
            self.sync()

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
        if self._split and not self.arm_ids:
            self._load_arms()
        stale = np.flatnonzero(self._stale) if arms is None else [i for i in arms if self._stale[i]]
        if self.physics == "dynamic":  # the copy of a world stepped elsewhere: velocities too
            for i in stale:
                self._reset_joints(self.arm_ids[i], self.joint_indices, [[v] for v in self.q[i].tolist()],
                                   [[v] for v in self.dq[i].tolist()])
        else:
            for i in stale:
                self._reset_joints(self.arm_ids[i], self.joint_indices, [[v] for v in self.q[i].tolist()])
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
            if self._split:
                for w in self._physics:
                    w.client.resetBasePositionAndOrientation(w.obstacle_ids[k], p.tolist(), (0, 0, 0, 1))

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
        self._check_open()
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
            rows = self._command.tolist() if d.actuator_lag > 0 or sub == 0 else None
            for p in self._physics:
                if rows is not None:
                    motors = p.motors
                    for i, arm in zip(p.arms, p.arm_ids):
                        motors(arm, joints, mode, targetVelocities=rows[i], forces=forces)
                p.step()
        self.read_joint_state()
        if self._split:
            self._stale.fill(True)
            if not self.lazy_sync:
                self.sync()
        return np.zeros(len(self.q), dtype=bool)

    def read_joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities (N, m) of all arms, read from PyBullet in one pass."""
        self._check_open()
        joints, shape = self.joint_indices, (self.num_arms, len(self.joint_indices))
        states = [s for p in self._physics for arm in p.arm_ids for s in p.get_joints(arm, joints)]
        q = np.array([s[0] for s in states]).reshape(shape)
        dq = np.array([s[1] for s in states]).reshape(shape)
        if self._read_order is not None:  # rows are in the physics worlds' order
            q[self._read_order], dq[self._read_order] = q.copy(), dq.copy()
        self.q, self.dq = q, dq
        return self.q, self.dq

    def link_frames(self, arm: int, links: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World positions (L, 3) and quaternions (L, 4) of an arm's URDF link frames, from
        PyBullet's own forward kinematics (single precision; for checks and debugging)."""
        self._check_open()
        self.sync([arm])
        links = list(self.joint_indices if links is None else links)
        states = self._client.getLinkStates(self.arm_ids[arm], links, computeForwardKinematics=1)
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
        self._check_open()
        if self._split:  # the state lives in the clients that step the arms
            key = len(self._saved)
            self._saved[key] = [p.client.saveState() for p in self._physics]
            return key
        self.sync()
        return self._client.saveState()

    def restore(self, state_id: int, q: np.ndarray, dq: np.ndarray, command: np.ndarray) -> None:
        """Restore a :meth:`save` and the world's own joint state and lagged motor command."""
        self._check_open()
        if self._split:
            for p, sid in zip(self._physics, self._saved[state_id]):
                p.client.restoreState(stateId=sid)
        else:
            self._client.restoreState(stateId=state_id)
        self.q, self.dq, self._command = q.copy(), dq.copy(), command.copy()
        self._stale[:] = self._split  # (saved in sync: save() syncs first)
        if self._split and not self.lazy_sync:
            self.sync()

    # --- distances --------------------------------------------------------------------------
    def proximity(self, origins: np.ndarray, tools: np.ndarray, influence: float) -> Proximity:
        """Closest points between arm links and obstacles, and between arms, within ``influence`` [m].

        ``origins`` (N, m, 3) and ``tools`` (N, 3) are the current joint origins and tool points
        (from :func:`coop_marl.sim.kinematics.forward`); they bound each arm by a padded box so that
        PyBullet is only asked about pairs that can be within ``influence``.
        """
        self._check_open()
        arm_pairs, obstacle_pairs = self._near_pairs(origins, tools, influence)
        if not arm_pairs and not obstacle_pairs:
            return _EMPTY
        split = self._split
        if not split and self._stale.any():
            self.sync(sorted({i for i, _ in obstacle_pairs} | {a for pair in arm_pairs for a in pair}))
        rows: dict[tuple[int, int, str], tuple] = {}

        def keep(arm, link, other, dist, normal, point, vel):
            key = (arm, link, other)
            if key not in rows or dist < rows[key][0]:
                rows[key] = (dist, normal, point, vel)

        def arm_and_obstacle(i, k):
            if not split:
                return self._closest(self.arm_ids[i], self.obstacle_ids[k], influence)
            w, body = self._home[i]  # every physics world has every obstacle
            return self._physics[w].closest(body, self._physics[w].obstacle_ids[k], influence)

        def two_arms(i, j):
            if split:
                (wi, bi), (wj, bj) = self._home[i], self._home[j]
                if wi == wj:
                    return self._physics[wi].closest(bi, bj, influence)
                self.sync([i, j])  # arms of two clients: asked of the main one
            return self._closest(self.arm_ids[i], self.arm_ids[j], influence)

        for i, k in obstacle_pairs:
            name, vel = f"obstacle_{k}", self.obstacle_velocity[k]
            for p in arm_and_obstacle(i, k):
                keep(i, p[3], name, p[8], p[7], p[5], vel)
        zero = np.zeros(3)
        for i, j in arm_pairs:
            for p in two_arms(i, j):
                n = np.asarray(p[7])
                keep(i, p[3], f"arm_{j}", p[8], n, p[5], zero)
                keep(j, p[4], f"arm_{i}", p[8], -n, p[6], zero)
        if not rows:
            return _EMPTY
        keys = list(rows)
        vals = list(rows.values())
        arm = np.array([k[0] for k in keys])
        link = np.array([k[1] for k in keys])
        return Proximity(
            arm=arm,
            link=link,
            joints=self._joints_moving_link[link + 1],
            other=tuple(k[2] for k in keys),
            distance=np.array([v[0] for v in vals], dtype=float),
            normal=np.array([v[1] for v in vals], dtype=float).reshape(-1, 3),
            point=np.array([v[2] for v in vals], dtype=float).reshape(-1, 3),
            other_velocity=np.array([v[3] for v in vals], dtype=float).reshape(-1, 3),
        )

    def _near_pairs(self, origins: np.ndarray, tools: np.ndarray, influence: float) -> tuple[list, list]:
        """(arm i, arm j) and (arm i, obstacle k) pairs whose padded boxes are within ``influence``."""
        pad = self.robot.link_radius
        if kernels.AVAILABLE:
            arm_pairs, obs_pairs = self._arm_pair_buf, self._obstacle_pair_buf
            na, no = kernels.prune_kernel(self._base_pos, np.ascontiguousarray(origins), np.ascontiguousarray(tools),
                                           pad, self.obstacle_position, self._obstacle_extent, influence, arm_pairs, obs_pairs)
            return (arm_pairs[:na].tolist() if na else []), (obs_pairs[:no].tolist() if no else [])
        olo = self.obstacle_position - self._obstacle_extent
        ohi = self.obstacle_position + self._obstacle_extent
        pts = np.concatenate([self.bases[:, None, :3, 3], origins, tools[:, None]], axis=1)
        lo, hi = pts.min(axis=1) - pad, pts.max(axis=1) + pad
        obstacle_pairs = []
        if len(self.obstacle_ids):
            gap = np.maximum(0.0, np.maximum(olo[None] - hi[:, None], lo[:, None] - ohi[None]))
            obstacle_pairs = np.argwhere(np.linalg.norm(gap, axis=2) < influence).tolist()
        arm_pairs = _overlapping_pairs(lo, hi, influence, self._all_pairs) if self.num_arms > 1 else []
        return arm_pairs, obstacle_pairs

    # --- rendering --------------------------------------------------------------------------
    def set_marker(self, name: str, position, radius: float = 0.02, rgba=(1.0, 0.1, 0.1, 0.9)) -> None:
        """Show a visual-only sphere (no collision shape) named ``name`` at ``position`` [m]."""
        self._check_open()
        c = self._client
        if name not in self._markers:
            vis = c.createVisualShape(c.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba))
            self._markers[name] = c.createMultiBody(0.0, -1, vis, basePosition=list(position))
        else:
            c.resetBasePositionAndOrientation(self._markers[name], list(position), (0, 0, 0, 1))

    def render(self, width: int, height: int, target, distance: float, yaw: float, pitch: float) -> np.ndarray:
        """An (height, width, 3) uint8 image from the TinyRenderer (works headless)."""
        self._check_open()
        self.sync()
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
        return self._client._client

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Disconnect the PyBullet client. Safe to call more than once."""
        if not self._closed:
            self._closed = True
            for c in [self._client] + [p.client for p in self._physics if p.client is not self._client]:
                try:
                    c.disconnect()
                except pybullet.error:  # pragma: no cover - already gone
                    pass

    def __del__(self):
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass


def _overlapping_pairs(lo: np.ndarray, hi: np.ndarray, margin: float, all_pairs: np.ndarray | None) -> list[tuple[int, int]]:
    """Pairs i < j of boxes [lo, hi] (N, 3) closer than ``margin`` [m].

    Every pair (``all_pairs``) for a few boxes; for many, a k-d tree on the box centres
    first (O(N log N)).
    """
    if all_pairs is not None:
        cand = all_pairs
    else:
        centre, half = (lo + hi) / 2, np.linalg.norm(hi - lo, axis=1) / 2
        cand = cKDTree(centre).query_pairs(2 * half.max() + margin, output_type="ndarray")
        if not len(cand):
            return []
    i, j = cand[:, 0], cand[:, 1]
    gap = np.maximum(0.0, np.maximum(lo[j] - hi[i], lo[i] - hi[j]))
    keep = np.einsum("ij,ij->i", gap, gap) < margin * margin
    return cand[keep].tolist()


@functools.lru_cache(maxsize=64)
def _far(num_arms: int) -> np.ndarray:
    out = np.full(num_arms, np.inf)
    out.flags.writeable = False
    return out


_EMPTY = Proximity(
    arm=np.zeros(0, dtype=int),
    link=np.zeros(0, dtype=int),
    joints=np.zeros(0, dtype=int),
    other=(),
    distance=np.zeros(0),
    normal=np.zeros((0, 3)),
    point=np.zeros((0, 3)),
    other_velocity=np.zeros((0, 3)),
)


def _load_arm(c: BulletClient, robot: RobotSpec, T: np.ndarray, visual: bool = True) -> int:
    """Load one fixed-base arm with its root link at pose ``T`` (4, 4); returns its body id.
    Without ``visual`` its meshes for rendering are not loaded (a client that only steps)."""
    flags = c.URDF_USE_INERTIA_FROM_FILE | (0 if visual else c.URDF_IGNORE_VISUAL_SHAPES)
    return c.loadURDF(str(robot.urdf_path), basePosition=T[:3, 3].tolist(), baseOrientation=_matrix_to_quaternion(T[:3, :3]),
                      useFixedBase=True, flags=flags)


def _obstacle_body(c: BulletClient, ob: ObstacleSpec, visual: bool) -> int:
    """A static (mass 0) sphere or box where ``ob`` starts; with its colour when ``visual``."""
    if ob.shape == "sphere":
        col = c.createCollisionShape(c.GEOM_SPHERE, radius=ob.size[0])
        vis = c.createVisualShape(c.GEOM_SPHERE, radius=ob.size[0], rgbaColor=ob.color) if visual else -1
    else:
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=list(ob.size))
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=list(ob.size), rgbaColor=ob.color) if visual else -1
    return c.createMultiBody(0.0, col, vis, basePosition=list(ob.position))


def _matrix_to_quaternion(R: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    return [float(v) for v in q]
