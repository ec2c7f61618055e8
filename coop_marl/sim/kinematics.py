"""Forward kinematics, Jacobians, kinematic Hessians and manipulability, batched over arms.

Everything here is plain float64 numpy, independent of PyBullet (whose link states are single
precision). Arrays carry the arm index first: ``N`` arms of ``m`` revolute joints each.

Conventions (world frame throughout, lengths in [m], angles in [rad]):

* ``origins[n, k]`` is the world position of joint ``k``'s frame (a point on its axis),
  ``axes[n, k]`` the world-frame unit axis of joint ``k``.
* ``jacobian[n]`` is the 3×m position Jacobian of the tool point, column ``k`` being
  ``axes[k] × (r − origins[k])`` (geometric Jacobian of a revolute chain).
* ``hessian[n, j]`` is ∂J/∂θ_j (3×m): for column k it equals ``a_min(j,k) × J_max(j,k)``,
  the analytic kinematic Hessian of the chain.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import RobotError
from . import kernels

__all__ = [
    "Chain",
    "KinematicState",
    "compute_state",
    "compute_state_numpy",
    "cross",
    "forward",
    "hessian",
    "jacobian",
    "manipulability",
    "manipulability_gradient",
    "manipulability_gradient_from_hessian",
    "point_jacobian",
    "pose_matrix",
    "rpy_matrix",
]


def rpy_matrix(rpy) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles [rad] (fixed axes: R = Rz·Ry·Rx)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def pose_matrix(position, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Homogeneous 4×4 transform from a position [m] and roll-pitch-yaw [rad]."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis with broadcasting.

    Small arrays (a few arms) go through one einsum with the Levi-Civita tensor, cheaper than
    ``np.cross`` there; large ones through component products.
    """
    if a.size <= 256 and b.size <= 256:
        return np.einsum("ijk,...j,...k->...i", _LEVI_CIVITA, a, b)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


@dataclass(frozen=True, eq=False)
class Chain:
    """A serial chain of revolute joints read from a URDF, from the root link to a tool point.

    Attributes:
        joint_names: the movable joints in chain order.
        offsets: (m, 4, 4) fixed transform from joint k−1's frame (the root link frame for
            k = 0) to joint k's frame at θ_k = 0; fixed joints in between are folded in.
        local_axes: (m, 3) joint axes in their own frames (unit vectors).
        tool: (4, 4) fixed transform from the last joint's frame to the tool point frame.
    """

    joint_names: tuple[str, ...]
    offsets: np.ndarray
    local_axes: np.ndarray
    tool: np.ndarray

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @cached_property
    def offset_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """The offsets' first two columns (m, 4), contiguous, for the z-axis fast path."""
        return np.ascontiguousarray(self.offsets[..., 0]), np.ascontiguousarray(self.offsets[..., 1])

    @cached_property
    def z_axes(self) -> bool:
        """True when every joint turns about its own z axis (the common URDF convention)."""
        return bool(np.all(self.local_axes == np.array([0.0, 0.0, 1.0])))

    @classmethod
    def from_urdf(cls, path: str | Path, tool_link: str, tool_offset) -> Chain:
        """Parse the chain from the URDF root to ``tool_link``, plus a tool offset [m] in that link."""
        root = ET.parse(path).getroot()
        by_child = {}
        for joint in root.iter("joint"):
            by_child[joint.find("child").get("link")] = joint
        if tool_link not in by_child:
            raise RobotError(
                f"tool link {tool_link!r} is not the child of any joint in {path}; "
                f"expected one of {sorted(by_child)}"
            )
        path_joints = []
        link = tool_link
        while link in by_child:
            joint = by_child[link]
            path_joints.append(joint)
            link = joint.find("parent").get("link")
        path_joints.reverse()

        names, offsets, axes = [], [], []
        pending = np.eye(4)
        for joint in path_joints:
            origin = joint.find("origin")
            xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()] if origin is not None else [0, 0, 0]
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()] if origin is not None else [0, 0, 0]
            pending = pending @ pose_matrix(xyz, rpy)
            kind = joint.get("type")
            if kind == "fixed":
                continue
            if kind not in ("revolute", "continuous"):
                raise RobotError(
                    f"joint {joint.get('name')!r} on the path to {tool_link!r} is {kind!r}; "
                    "only revolute and fixed joints are supported in the arm chain"
                )
            axis_el = joint.find("axis")
            axis = np.array([float(v) for v in axis_el.get("xyz").split()]) if axis_el is not None else np.array([1.0, 0, 0])
            names.append(joint.get("name"))
            offsets.append(pending)
            axes.append(axis / np.linalg.norm(axis))
            pending = np.eye(4)
        tool = pending @ pose_matrix(tool_offset)
        return cls(tuple(names), np.array(offsets), np.array(axes), tool)


def _joint_transforms(chain: Chain, q: np.ndarray) -> np.ndarray:
    """(N, m, 4, 4) transforms from joint k−1's frame to joint k's frame rotated by q_k [rad]."""
    O = chain.offsets
    s, c = np.sin(q)[..., None], np.cos(q)[..., None]
    if chain.z_axes:
        # Offset · Rz(q) only mixes the offset's first two columns.
        local = np.empty(q.shape + (4, 4))
        local[..., 2:] = O[..., 2:]
        O0, O1 = chain.offset_columns
        local[..., 0] = c * O0 + s * O1
        local[..., 1] = c * O1 - s * O0
        return local
    # Rodrigues: R = I + sin(q) K + (1 − cos(q)) K², K the skew matrix of the local axis.
    x, y, z = chain.local_axes.T
    K = np.zeros((chain.dof, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -z, y, -x
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = z, -y, x
    R = np.zeros(q.shape + (4, 4))
    R[..., :3, :3] = np.eye(3) + s[..., None] * K + (1.0 - c[..., None]) * (K @ K)
    R[..., 3, 3] = 1.0
    return O @ R


def forward(chain: Chain, bases: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame joint frames, joint axes and tool point of N arms.

    Args:
        chain: the robot's kinematic chain.
        bases: (N, 4, 4) world transforms of the root links.
        q: (N, m) joint angles [rad].

    Returns:
        ``frames`` (N, m, 4, 4) joint frames (joint origins are ``frames[:, :, :3, 3]``),
        ``axes`` (N, m, 3) world joint axes, ``tool`` (N, 3) tool point [m].
    """
    local = _joint_transforms(chain, q)
    frames = np.empty_like(local)
    T = bases
    for k in range(chain.dof):
        T = np.matmul(T, local[:, k], out=frames[:, k])
    if chain.z_axes:
        axes = frames[:, :, :3, 2]
    else:
        axes = np.einsum("nkij,kj->nki", frames[:, :, :3, :3], chain.local_axes)
    tool = (T @ chain.tool)[:, :3, 3]
    return frames, axes, tool


def jacobian(axes: np.ndarray, origins: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(N, 3, m) position Jacobian of a world point [m] rigidly attached after the last joint."""
    return cross(axes, point[:, None, :] - origins).swapaxes(-1, -2)


def point_jacobian(
    axes: np.ndarray, origins: np.ndarray, point: np.ndarray, num_joints: int
) -> np.ndarray:
    """(3, m) Jacobian of a world point [m] fixed to a link moved by the first ``num_joints`` joints.

    ``axes`` and ``origins`` are one arm's (m, 3) world joint axes and origins. Columns of
    joints after the link are zero.
    """
    J = np.zeros((3, axes.shape[0]))
    if num_joints:
        J[:, :num_joints] = cross(axes[:num_joints], point - origins[:num_joints]).T
    return J


def hessian(axes: np.ndarray, J: np.ndarray) -> np.ndarray:
    """(N, m, 3, m) kinematic Hessian: ``H[n, j, :, k] = ∂J[n, :, k] / ∂θ_j``.

    For a revolute chain, ∂J_k/∂θ_j = a_j × J_k when j ≤ k and a_k × J_j when j > k.
    """
    m = axes.shape[1]
    C = cross(axes[:, :, None, :], J.swapaxes(1, 2)[:, None, :, :])  # C[n, j, k] = a_j × J_k
    upper = np.triu(np.ones((m, m), dtype=bool))[None, :, :, None]
    H = np.where(upper, C, C.swapaxes(1, 2))
    return H.transpose(0, 1, 3, 2)


def manipulability(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yoshikawa manipulability μ = sqrt(det(J Jᵀ)) (N,) and (J Jᵀ)⁻¹ (N, 3, 3).

    At an exact singularity (det = 0) μ is 0 and the returned inverse is 0 for that arm, so
    that ∂μ/∂θ comes out 0 rather than NaN.
    """
    M = J @ J.swapaxes(1, 2)
    det = np.linalg.det(M)
    try:
        M_inv = np.linalg.inv(M)
    except np.linalg.LinAlgError:
        # adjugate of the symmetric M: its rows are cross products of the other rows
        adj = cross(M[:, _NEXT], M[:, _PREV])
        M_inv = adj / np.where(det > 0.0, det, np.inf)[:, None, None]
    return np.sqrt(np.maximum(det, 0.0)), M_inv


_NEXT, _PREV = [1, 2, 0], [2, 0, 1]


def manipulability_gradient(
    J: np.ndarray, axes: np.ndarray, mu: np.ndarray, M_inv: np.ndarray
) -> np.ndarray:
    """(N, m) ∂μ/∂θ_j = μ · tr((J Jᵀ)⁻¹ (∂J/∂θ_j) Jᵀ), contracted without forming the Hessian.

    With P = Jᵀ(J Jᵀ)⁻¹ (row k: P_k) and the Hessian columns of :func:`hessian`,
    tr(...) = Σ_k (∂J_k/∂θ_j)·P_k = a_j · Σ_{k≥j} (J_k × P_k) + J_j · Σ_{k<j} (P_k × a_k),
    which costs O(m) instead of O(m²) per arm. :func:`manipulability_gradient_from_hessian`
    is the direct form (tests check both against finite differences).
    """
    Jc = J.swapaxes(1, 2)  # (N, m, 3) columns J_k
    P = Jc @ M_inv  # (N, m, 3)
    S = np.cumsum(cross(Jc, P)[:, ::-1], axis=1)[:, ::-1]  # Σ_{k≥j} J_k × P_k
    PxA = cross(P, axes)
    T = np.cumsum(PxA, axis=1) - PxA  # Σ_{k<j} P_k × a_k
    return mu[:, None] * (np.einsum("nji,nji->nj", axes, S) + np.einsum("nji,nji->nj", Jc, T))


def manipulability_gradient_from_hessian(
    J: np.ndarray, H: np.ndarray, mu: np.ndarray, M_inv: np.ndarray
) -> np.ndarray:
    """(N, m) ∂μ/∂θ from the full kinematic Hessian ``H`` (N, m, 3, m) of :func:`hessian`."""
    pinv = J.swapaxes(1, 2) @ M_inv  # (N, m, 3) = Jᵀ (J Jᵀ)⁻¹
    return mu[:, None] * np.einsum("njak,nka->nj", H, pinv)


@dataclass(slots=True, eq=False)
class KinematicState:
    """One snapshot of every arm's kinematics, computed once per step and shared.

    Shapes: N arms, m joints. World frame; [m], [rad], [rad/s].
    """

    q: np.ndarray  # (N, m)
    dq: np.ndarray  # (N, m)
    origins: np.ndarray  # (N, m, 3)
    axes: np.ndarray  # (N, m, 3)
    ee: np.ndarray  # (N, 3)
    jacobian: np.ndarray  # (N, 3, m)
    manipulability: np.ndarray  # (N,)
    manipulability_gradient: np.ndarray  # (N, m)


def compute_state(chain: Chain, bases: np.ndarray, q: np.ndarray, dq: np.ndarray) -> KinematicState:
    """Forward kinematics, J, μ and ∂μ/∂θ of all arms in one batched pass.

    Uses the compiled kernel of :mod:`coop_marl.sim.kernels` when numba is available, else
    :func:`compute_state_numpy`; both give the same numbers (tested to 1e-12).
    """
    if not kernels.AVAILABLE:
        return compute_state_numpy(chain, bases, q, dq)
    n, m = q.shape
    origins, axes = np.empty((n, m, 3)), np.empty((n, m, 3))
    ee, J = np.empty((n, 3)), np.empty((n, 3, m))
    mu, grad = np.empty(n), np.empty((n, m))
    kernels.state_kernel(
        chain.offsets, chain.local_axes, chain.tool, np.ascontiguousarray(bases, dtype=float),
        np.ascontiguousarray(q, dtype=float), origins, axes, ee, J, mu, grad,
    )
    return KinematicState(q, dq, origins, axes, ee, J, mu, grad)


def compute_state_numpy(chain: Chain, bases: np.ndarray, q: np.ndarray, dq: np.ndarray) -> KinematicState:
    """The numpy reference of :func:`compute_state`."""
    frames, axes, ee = forward(chain, bases, q)
    origins = frames[:, :, :3, 3]
    J = jacobian(axes, origins, ee)
    mu, M_inv = manipulability(J)
    grad = manipulability_gradient(J, axes, mu, M_inv)
    return KinematicState(q, dq, origins, axes, ee, J, mu, grad)
