"""PyBullet itself, quietly: its import, a client's creation without the banner on stdout, and
the bodies this package loads into a client (arms, obstacles). With :mod:`.clients` and
:mod:`.core`, the only code of coop_marl that talks to PyBullet."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import sys
from collections.abc import Iterator

import numpy as np

from ...specs import ObstacleSpec
from ..robots import RobotSpec

__all__ = ["BulletClient", "client_id", "display_available", "load_arm", "new_client", "obstacle_body", "pybullet", "pybullet_data", "quiet_stdout"]


@contextlib.contextmanager
def quiet_stdout(stream=None) -> Iterator[None]:
    """Keep PyBullet's C-level ``argv[0]=`` line per connection off stdout, which belongs to the
    command that uses the package (``stream``: another stream to silence, e.g. ``sys.stderr``
    for the "pybullet build time" banner of its import)."""
    stream = stream or sys.stdout
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):  # no real stream (some notebooks)
        yield
        return
    stream.flush()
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


with quiet_stdout(), quiet_stdout(sys.stderr):  # its banner: a command's stderr holds only what it says
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient



def new_client(gui: bool = False) -> BulletClient:
    """A private PyBullet client (headless ``DIRECT`` unless ``gui``), ``pybullet_data`` on its path."""
    with quiet_stdout():
        c = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
    c.setAdditionalSearchPath(pybullet_data.getDataPath())
    return c


def client_id(c: BulletClient) -> int:
    """PyBullet's id of client ``c`` (``pybullet_utils`` keeps it as ``_client``, with no public name)."""
    return c._client


def display_available() -> bool:
    """Whether PyBullet's GUI can open here: always on macOS and Windows, with an X or Wayland
    display elsewhere (PyBullet's GUI exits the whole process when it cannot connect)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))

def load_arm(c: BulletClient, robot: RobotSpec, T: np.ndarray, visual: bool = True) -> int:
    """Load one fixed-base arm with its root link at pose ``T`` (4, 4); returns its body id.
    Without ``visual`` its meshes for rendering are not loaded (a client that only steps)."""
    flags = c.URDF_USE_INERTIA_FROM_FILE | (0 if visual else c.URDF_IGNORE_VISUAL_SHAPES)
    return c.loadURDF(str(robot.urdf_path), basePosition=T[:3, 3].tolist(), baseOrientation=matrix_to_quaternion(T[:3, :3]),
                      useFixedBase=True, flags=flags)


def obstacle_body(c: BulletClient, ob: ObstacleSpec, visual: bool) -> int:
    """A static (mass 0) sphere or box where ``ob`` starts; with its colour when ``visual``."""
    if ob.shape == "sphere":
        col = c.createCollisionShape(c.GEOM_SPHERE, radius=ob.size[0])
        vis = c.createVisualShape(c.GEOM_SPHERE, radius=ob.size[0], rgbaColor=ob.color) if visual else -1
    else:
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=list(ob.size))
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=list(ob.size), rgbaColor=ob.color) if visual else -1
    return c.createMultiBody(0.0, col, vis, basePosition=list(ob.position))


def matrix_to_quaternion(R: np.ndarray) -> list[float]:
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
