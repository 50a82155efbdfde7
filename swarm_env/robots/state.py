"""Engine-free parts of the robot world: the planar state, colours and the display probe."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm_env.output.colors import TAB10

__all__ = ["GROUND_RGBA", "ROBOT_COLORS", "RobotState", "display_available"]

FloatArray = NDArray[np.float64]

#: Chassis colours (matplotlib's tab10, RGB 0-255), assigned to robots in order and cycled
#: beyond ten robots.
ROBOT_COLORS = TAB10
#: Ground colour (RGB 0-1): a plain light grey, so robot colours stand out in renders.
GROUND_RGBA = (0.85, 0.85, 0.85, 1.0)


def display_available() -> bool:
    """Whether PyBullet's GUI can open a window here (an X server on Linux).

    Local displays (``:N``) are probed through their socket; other ``DISPLAY`` values
    are trusted. Other platforms need no X server.
    """
    if not sys.platform.startswith("linux"):
        return True
    display = os.environ.get("DISPLAY", "")
    if not display:
        return False
    host, _, rest = display.rpartition(":")
    if host not in ("", "unix"):
        return True
    number = rest.split(".")[0]
    return number.isdigit() and os.path.exists(f"/tmp/.X11-unix/X{number}")


@dataclass(frozen=True)
class RobotState:
    """Planar state of N robots (fresh arrays on every :meth:`RobotWorld.state` call).

    Attributes
    ----------
    position : (N, 2) array, metres
        Base (wheel-axle midpoint) positions in the world frame.
    heading : (N,) array, radians
        Yaw angles in [-pi, pi].
    velocity : (N, 2) array, m/s
        Planar linear velocity of the base.
    yaw_rate : (N,) array, rad/s
        Angular velocity about the world z axis.
    """

    position: FloatArray
    heading: FloatArray
    velocity: FloatArray
    yaw_rate: FloatArray
