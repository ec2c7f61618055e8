"""Arms whose PyBullet collision shapes are shared: one set of shapes per robot and client,
every arm a multibody over them (``docs/environment.md``, "Many arms").

``loadURDF`` builds an arm's collision shapes anew for every body: 4.5 MB per iiwa (measured:
200 bodies of ``kuka_iiwa/model.urdf`` in one DIRECT client), so 10,000 arms would need 45 GB.
Here the robot's URDF is read once (its links' collision meshes and frames, its joints' origins
and axes), each link's collision shape is made once per client with ``createCollisionShape``,
and each arm is ``createMultiBody`` over those shapes: the same kinematic tree, joint order and
geometry. Every link shows one shared invisible visual shape: without one PyBullet makes a visual
from the collision shape for every body (a TinyRenderer instance of its mesh, 0.55 MB per iiwa
link measured), which is where most of the 4.5 MB went; so a world this large renders its
markers and the ground, not its arms. A world takes this path from :data:`SHARED_FROM` arms on, in kinematic
mode, and makes each arm's body only when something first needs it (a closest-point query that
involves the arm, :meth:`~coop_marl.sim.world.World.save`, :attr:`~coop_marl.sim.world.World.client_id`,
``arm_ids``); closest points agree with the URDF-loaded arms' to 1e-9 m (``tests/sim/test_shared.py``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from ...errors import WorldError

__all__ = ["SHARED_FROM", "SharedArms"]

#: from this many arms on, a kinematic world builds its arms over shared collision shapes
SHARED_FROM = 200


def _floats(text: str | None, default) -> list[float]:
    return [float(v) for v in text.split()] if text else list(default)


def _mesh_path(folder: Path, name: str) -> str:
    """A URDF mesh file name (relative, or ``package://``, which PyBullet reads from the URDF's folder) as a path."""
    path = folder / (name[len("package://"):] if name.startswith("package://") else name)
    if not path.is_file():
        raise WorldError(f"the URDF's collision mesh {name!r} is not at {path}; shared shapes need its mesh files")
    return str(path)


def _quaternion(rpy) -> list[float]:
    """URDF's fixed-axis roll, pitch, yaw as a quaternion (x, y, z, w)."""
    r, p, y = (0.5 * v for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy]


@dataclass
class _Link:
    name: str
    mass: float
    inertial_xyz: list
    inertial_rpy: list
    collisions: list  # (mesh path, scale, xyz, rpy)


@dataclass
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: list
    rpy: list
    axis: list


class SharedArms:
    """The arms of one robot in one PyBullet client over one set of collision shapes."""

    KINDS = {"revolute": "JOINT_REVOLUTE", "continuous": "JOINT_REVOLUTE", "prismatic": "JOINT_PRISMATIC", "fixed": "JOINT_FIXED"}

    def __init__(self, client, urdf_path: Path):
        self.client = c = client
        root = ET.parse(urdf_path).getroot()
        folder = Path(urdf_path).parent
        links = {}
        for el in root.findall("link"):
            inertial = el.find("inertial")
            origin = inertial.find("origin") if inertial is not None else None
            mass = inertial.find("mass") if inertial is not None else None
            cols = []
            for col in el.findall("collision"):
                geo, o = col.find("geometry"), col.find("origin")
                mesh = geo.find("mesh") if geo is not None else None
                if mesh is None:
                    raise WorldError(f"{urdf_path}: link {el.get('name')!r} has a collision shape that is no mesh; shared "
                                     "shapes read meshes only (load the URDF per arm: fewer arms than SHARED_FROM)")
                cols.append((_mesh_path(folder, mesh.get("filename")), _floats(mesh.get("scale"), (1, 1, 1)),
                             _floats(o.get("xyz") if o is not None else None, (0, 0, 0)),
                             _floats(o.get("rpy") if o is not None else None, (0, 0, 0))))
            links[el.get("name")] = _Link(el.get("name"), float(mass.get("value")) if mass is not None else 0.0,
                                          _floats(origin.get("xyz") if origin is not None else None, (0, 0, 0)),
                                          _floats(origin.get("rpy") if origin is not None else None, (0, 0, 0)), cols)
        joints = []
        for el in root.findall("joint"):
            o, ax = el.find("origin"), el.find("axis")
            joints.append(_Joint(el.get("name"), el.get("type"), el.find("parent").get("link"), el.find("child").get("link"),
                                 _floats(o.get("xyz") if o is not None else None, (0, 0, 0)),
                                 _floats(o.get("rpy") if o is not None else None, (0, 0, 0)),
                                 _floats(ax.get("xyz") if ax is not None else None, (1, 0, 0))))
        children = {j.child for j in joints}
        (base,) = [name for name in links if name not in children]
        order = self._depth_first(base, joints)  # PyBullet's joint order
        self.joint_names = [j.name for j in order]
        self.link_names = [j.child for j in order]  # (PyBullet's link k is joint k's child)
        index = {base: 0, **{j.child: k + 1 for k, j in enumerate(order)}}
        #: each link's parent link as ``getJointInfo`` reports it (-1: the base)
        self.parent_indices = [index[j.parent] - 1 for j in order]
        # a shared visual of nothing: without a visual shape PyBullet makes one from the collision shape for
        # every body (its TinyRenderer instance: 0.55 MB per iiwa link measured), which is what costs the memory
        self._visual = c.createVisualShape(c.GEOM_SPHERE, radius=1e-4, rgbaColor=[0, 0, 0, 0])
        self._base = self._shape(links[base])
        self._base_inertial = (links[base].inertial_xyz, _quaternion(links[base].inertial_rpy), links[base].mass)
        self._links = dict(
            linkMasses=[links[j.child].mass for j in order],
            linkCollisionShapeIndices=[self._shape(links[j.child]) for j in order],
            linkVisualShapeIndices=[self._visual] * len(order),
            linkPositions=[j.xyz for j in order],
            linkOrientations=[_quaternion(j.rpy) for j in order],
            linkInertialFramePositions=[links[j.child].inertial_xyz for j in order],
            linkInertialFrameOrientations=[_quaternion(links[j.child].inertial_rpy) for j in order],
            linkParentIndices=[index[j.parent] for j in order],
            linkJointTypes=[getattr(c, self.KINDS[j.kind]) for j in order],
            linkJointAxis=[j.axis for j in order],
        )

    @staticmethod
    def _depth_first(base: str, joints: list) -> list:
        """The joints depth first from the base, each link's children in the file's order."""
        out = []

        def visit(link):
            for j in joints:
                if j.parent == link:
                    out.append(j)
                    visit(j.child)

        visit(base)
        return out

    def _shape(self, link: _Link) -> int:
        """The link's collision shape in this client (-1: none), made once."""
        c = self.client
        if not link.collisions:
            return -1
        if len(link.collisions) == 1:
            path, scale, xyz, rpy = link.collisions[0]
            return c.createCollisionShape(c.GEOM_MESH, fileName=path, meshScale=scale, collisionFramePosition=xyz,
                                          collisionFrameOrientation=_quaternion(rpy))
        return c.createCollisionShapeArray(
            [c.GEOM_MESH] * len(link.collisions), fileNames=[x[0] for x in link.collisions],
            meshScales=[x[1] for x in link.collisions], collisionFramePositions=[x[2] for x in link.collisions],
            collisionFrameOrientations=[_quaternion(x[3]) for x in link.collisions])

    def load(self, position, orientation) -> int:
        """One fixed-base arm with its root link frame at ``position``, ``orientation`` (x, y, z, w)."""
        xyz, quat, mass = self._base_inertial
        return self.client.createMultiBody(
            baseMass=mass, baseCollisionShapeIndex=self._base, baseVisualShapeIndex=self._visual, basePosition=list(position),
            baseOrientation=list(orientation), baseInertialFramePosition=xyz, baseInertialFrameOrientation=quat,
            useMaximalCoordinates=False, **self._links)
