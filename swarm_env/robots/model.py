"""Kinematic parameters of the differential-drive robot, read from its URDF.

The URDF (``swarm_env/assets/diffdrive.urdf``) is the single place where the robot's numbers
live; :meth:`RobotModel.from_urdf` parses them with :mod:`xml.etree.ElementTree` so the
controller (wheel-speed conversion) and the physics engine can never disagree.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from swarm_env.assets import asset_path
from swarm_env.errors import ConfigError, MissingFileError
from swarm_env.validation import positive_float

__all__ = [
    "DEFAULT_URDF",
    "LEFT_WHEEL_JOINT",
    "RIGHT_WHEEL_JOINT",
    "RobotModel",
]

#: Asset name of the packaged robot.
DEFAULT_URDF = "diffdrive.urdf"
#: Joint names the URDF must use for the two driven wheels.
LEFT_WHEEL_JOINT = "left_wheel_joint"
RIGHT_WHEEL_JOINT = "right_wheel_joint"

_WHEEL_JOINT_TYPES = ("continuous", "revolute")


@dataclass(frozen=True)
class RobotModel:
    """Differential-drive parameters used by the controller and the simulator.

    Parameters
    ----------
    wheel_radius : float
        Radius r of the driven wheels, metres.
    axle_length : float
        Distance L between the two wheel contact points (wheel separation), metres.
    max_wheel_speed : float
        Wheel angular speed limit, rad/s (both directions).
    body_radius : float
        Radius of a circle about the base origin containing the robot's footprint: the
        chassis (half its diagonal) and the wheels (joint offset plus wheel radius, since
        the wheel collision shape is a sphere), metres; used for collision checks.
    urdf_path : pathlib.Path or None
        URDF the numbers came from; ``None`` for a purely kinematic model (no simulation).

    Raises
    ------
    InvalidValueError
        If a number is not finite and positive (the message names the field).
    """

    wheel_radius: float
    axle_length: float
    max_wheel_speed: float
    body_radius: float
    urdf_path: Path | None = None

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "axle_length", "max_wheel_speed", "body_radius"):
            object.__setattr__(self, name, positive_float(name, getattr(self, name)))
        if self.urdf_path is not None:
            object.__setattr__(self, "urdf_path", Path(self.urdf_path))

    @property
    def max_speed(self) -> float:
        """Straight-line speed limit ``wheel_radius * max_wheel_speed``, m/s."""
        return self.wheel_radius * self.max_wheel_speed

    @classmethod
    def from_urdf(cls, path: str | Path | None = None) -> RobotModel:
        """Read the parameters from a differential-drive URDF.

        Parameters
        ----------
        path : str, pathlib.Path or None
            URDF file; ``None`` uses the packaged ``diffdrive.urdf``.

        Returns
        -------
        RobotModel
            ``wheel_radius`` from the wheel links' geometry (cylinder or sphere; visual and
            collision shapes must agree, which catches a half-edited file),
            ``axle_length`` as the distance between the origins of ``left_wheel_joint`` and
            ``right_wheel_joint``, ``max_wheel_speed`` as the smaller of the two joints'
            ``<limit velocity>``, ``body_radius`` as the larger of half the diagonal of the
            box on the link both wheels are attached to and the wheels' reach from the base
            origin (in-plane joint offset plus wheel radius).

        Raises
        ------
        MissingFileError
            If the file does not exist (a ``FileNotFoundError``).
        ConfigError
            If the file is not valid XML, a required element or attribute is missing, the
            wheels differ in radius, a wheel's shapes disagree, or a number is not positive.
        """
        urdf = asset_path(DEFAULT_URDF) if path is None else Path(path)
        if not urdf.is_file():
            raise MissingFileError(f"URDF file not found: {urdf}")
        try:
            root = ET.parse(urdf).getroot()
        except ET.ParseError as exc:
            raise ConfigError(f"{urdf} is not valid XML: {exc}") from None
        links = {link.get("name"): link for link in root.iter("link")}
        joints = {joint.get("name"): joint for joint in root.iter("joint")}

        origins, limits, radii, parents = [], [], [], set()
        for joint_name in (LEFT_WHEEL_JOINT, RIGHT_WHEEL_JOINT):
            joint = joints.get(joint_name)
            if joint is None:
                raise ConfigError(
                    f"{urdf}: no joint named {joint_name!r}; joints present: {sorted(joints)}"
                )
            if joint.get("type") not in _WHEEL_JOINT_TYPES:
                raise ConfigError(
                    f"{urdf}: joint {joint_name!r} has type {joint.get('type')!r}, "
                    f"allowed: {list(_WHEEL_JOINT_TYPES)}"
                )
            origin = joint.find("origin")
            xyz = "0 0 0" if origin is None else origin.get("xyz", "0 0 0")
            origins.append(_floats(xyz, 3, f"{urdf}: joint {joint_name!r} origin xyz"))
            limit = joint.find("limit")
            if limit is None or limit.get("velocity") is None:
                raise ConfigError(f"{urdf}: joint {joint_name!r} needs <limit velocity=...>")
            limits.append(_floats(limit.get("velocity"), 1, f"{urdf}: {joint_name} velocity")[0])
            child, parent = joint.find("child"), joint.find("parent")
            if child is None or parent is None:
                raise ConfigError(f"{urdf}: joint {joint_name!r} needs <parent> and <child>")
            parents.add(parent.get("link"))
            radii.append(_wheel_radius(urdf, links, child.get("link")))

        if not math.isclose(radii[0], radii[1], rel_tol=1e-9):
            # The unicycle conversion assumes one wheel radius.
            raise ConfigError(f"{urdf}: wheel radii differ ({radii[0]} m vs {radii[1]} m)")
        if len(parents) != 1:
            raise ConfigError(f"{urdf}: the wheel joints have different parents {sorted(parents)}")
        box = _box_size(urdf, links, parents.pop())
        return cls(
            wheel_radius=radii[0],
            axle_length=math.dist(origins[0], origins[1]),
            max_wheel_speed=min(limits),
            body_radius=max(
                0.5 * math.hypot(box[0], box[1]),
                *(math.hypot(o[0], o[1]) + radii[0] for o in origins),
            ),
            urdf_path=urdf.resolve(),
        )


def _floats(text: str | None, count: int, what: str) -> list[float]:
    """Parse ``count`` whitespace-separated floats or raise ConfigError naming ``what``."""
    try:
        values = [float(item) for item in (text or "").split()]
    except ValueError:
        values = []
    if len(values) != count:
        raise ConfigError(f"{what} must be {count} number(s), got {text!r}")
    return values


def _wheel_radius(urdf: Path, links: dict[str | None, ET.Element], link_name: str | None) -> float:
    """Radius shared by all cylinder/sphere shapes (visual and collision) of a wheel link."""
    link = links.get(link_name)
    if link is None:
        raise ConfigError(f"{urdf}: link {link_name!r} not found; links present: {sorted(links)}")
    radii = {}
    for section in ("collision", "visual"):
        for element in link.iter(section):
            for shape in ("cylinder", "sphere"):
                geometry = element.find(f"geometry/{shape}")
                if geometry is not None:
                    what = f"{urdf}: link {link_name!r} {section} {shape} radius"
                    radii[f"{section} {shape}"] = _floats(geometry.get("radius"), 1, what)[0]
    if not radii:
        raise ConfigError(f"{urdf}: link {link_name!r} has no cylinder or sphere geometry")
    values = list(radii.values())
    if not all(math.isclose(r, values[0], rel_tol=1e-9) for r in values):
        raise ConfigError(
            f"{urdf}: link {link_name!r} shapes disagree on the wheel radius: {radii}"
        )
    return values[0]


def _box_size(
    urdf: Path, links: dict[str | None, ET.Element], link_name: str | None
) -> list[float]:
    """Size (x, y, z) of the first box of a link, collision shape preferred, else visual."""
    link = links.get(link_name)
    if link is None:
        raise ConfigError(f"{urdf}: link {link_name!r} not found; links present: {sorted(links)}")
    for section in ("collision", "visual"):
        for element in link.iter(section):
            geometry = element.find("geometry/box")
            if geometry is not None:
                what = f"{urdf}: link {link_name!r} box size"
                return _floats(geometry.get("size"), 3, what)
    raise ConfigError(f"{urdf}: chassis link {link_name!r} has no <box size=...> geometry")
