"""Robot specifications: URDF, controlled joints, limits from the manufacturers, tool point.

A new robot is its :class:`RobotSpec` passed to :func:`register_robot` (here, or in a module of
one's own imported before the env is made) plus its URDF (``docs/extending.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pybullet_data

from ..errors import RobotError, nearest
from .kinematics import Chain, forward

__all__ = ["ROBOTS", "RobotSpec", "get_robot", "register_robot"]


@dataclass(frozen=True)
class RobotSpec:
    """Everything the package knows about one robot model.

    Attributes:
        name: registry key (``"iiwa"``, ``"panda"``).
        urdf: path relative to ``pybullet_data``, or an absolute path to one's own URDF.
        joint_names: the controlled revolute joints, base to tip.
        tool_link: URDF link carrying the tool point; ``tool_offset`` [m] in that link's frame.
        lower, upper: joint angle limits [rad].
        velocity_limits: manufacturer's joint speed limits [rad/s].
        force_limits: manufacturer's joint torque limits [N·m] (dynamic mode).
        home: a configuration away from singularities and limits [rad].
        link_radius: generous radius [m] of the link geometry around the joint-origin polyline,
            used only to skip distance queries between things that are surely far apart.
        fixed_joints: positions [rad or m] held by joints that are not controlled (grippers).
        source: where the limits come from.
    """

    name: str
    urdf: str
    joint_names: tuple[str, ...]
    tool_link: str
    tool_offset: tuple[float, float, float]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity_limits: tuple[float, ...]
    force_limits: tuple[float, ...]
    home: tuple[float, ...]
    link_radius: float = 0.15
    fixed_joints: dict[str, float] = field(default_factory=dict)
    source: str = ""

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @property
    def urdf_path(self) -> Path:
        return Path(pybullet_data.getDataPath()) / self.urdf

    @cached_property
    def chain(self) -> Chain:
        chain = Chain.from_urdf(self.urdf_path, self.tool_link, self.tool_offset)
        if chain.joint_names != self.joint_names:
            raise RobotError(
                f"robot {self.name!r}: the URDF chain to {self.tool_link!r} has joints "
                f"{chain.joint_names}, expected {self.joint_names}"
            )
        return chain

    @cached_property
    def home_tool_position(self) -> np.ndarray:
        """Tool point [m] at ``home`` in the root link frame."""
        _, _, tool = forward(self.chain, np.eye(4)[None], np.asarray(self.home)[None])
        return tool[0]

    @cached_property
    def reach(self) -> float:
        """Upper bound [m] of the tool's distance from the root link origin."""
        lengths = np.linalg.norm(self.chain.offsets[:, :3, 3], axis=1).sum()
        return float(lengths + np.linalg.norm(self.chain.tool[:3, 3]))

    @property
    def lower_array(self) -> np.ndarray:
        return np.asarray(self.lower, dtype=float)

    @property
    def upper_array(self) -> np.ndarray:
        return np.asarray(self.upper, dtype=float)

    @property
    def velocity_array(self) -> np.ndarray:
        return np.asarray(self.velocity_limits, dtype=float)


_deg = np.pi / 180.0

IIWA = RobotSpec(
    name="iiwa",
    urdf="kuka_iiwa/model.urdf",
    joint_names=tuple(f"lbr_iiwa_joint_{k}" for k in range(1, 8)),
    tool_link="lbr_iiwa_link_7",
    tool_offset=(0.0, 0.0, 0.045),  # link 7 frame to the media flange
    lower=(-2.96705972839, -2.09439510239, -2.96705972839, -2.09439510239, -2.96705972839, -2.09439510239, -3.05432619099),
    upper=(2.96705972839, 2.09439510239, 2.96705972839, 2.09439510239, 2.96705972839, 2.09439510239, 3.05432619099),
    velocity_limits=tuple(round(v * _deg, 4) for v in (85, 85, 100, 75, 130, 135, 135)),
    force_limits=(320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0),
    home=(0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0),
    source=(
        "KUKA LBR iiwa 14 R820 data sheet (the geometry of pybullet_data's model.urdf): "
        "85, 85, 100, 75, 130, 135, 135 deg/s and 320, 320, 176, 176, 110, 40, 40 N·m; "
        "the URDF's 10 rad/s is not a real limit"
    ),
)

PANDA = RobotSpec(
    name="panda",
    urdf="franka_panda/panda.urdf",
    joint_names=tuple(f"panda_joint{k}" for k in range(1, 8)),
    tool_link="panda_grasptarget",
    tool_offset=(0.0, 0.0, 0.0),
    lower=(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
    upper=(2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
    velocity_limits=(2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    force_limits=(87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
    home=(0.0, -0.2, 0.0, -2.0, 0.0, 1.9, 0.785),
    fixed_joints={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
    source="Franka Emika Panda robot and interface specifications (FCI documentation)",
)

ROBOTS: dict[str, RobotSpec] = {r.name: r for r in (IIWA, PANDA)}


def register_robot(spec: RobotSpec) -> RobotSpec:
    """Make ``robot = "<spec.name>"`` usable in scenarios. The URDF must exist and name every
    joint of ``spec`` (checked when the first env is built); a name taken is an error."""
    if not isinstance(spec, RobotSpec):
        raise RobotError(f"register_robot() takes a RobotSpec; got {type(spec).__name__}")
    if spec.name in ROBOTS and ROBOTS[spec.name] != spec:
        raise RobotError(f"robot {spec.name!r} is registered already; give the new one another name")
    if not spec.urdf_path.is_file():
        raise RobotError(f"robot {spec.name!r}: URDF {str(spec.urdf_path)!r} not found; give a path relative to "
                         "pybullet_data or an absolute one")
    n = len(spec.joint_names)
    for field_name in ("lower", "upper", "velocity_limits", "force_limits", "home"):
        if len(getattr(spec, field_name)) != n:
            raise RobotError(f"robot {spec.name!r}: {field_name} has {len(getattr(spec, field_name))} values for {n} joints")
    ROBOTS[spec.name] = spec
    return spec


def get_robot(name: str | RobotSpec) -> RobotSpec:
    """The :class:`RobotSpec` registered under ``name``."""
    if isinstance(name, RobotSpec):
        return name
    try:
        return ROBOTS[name]
    except KeyError:
        raise RobotError(
            f"unknown robot {name!r}{nearest(name, ROBOTS)}; expected one of {sorted(ROBOTS)} "
            "(register a new one with coop_marl.sim.robots.register_robot before making the env)"
        ) from None
