"""Frame rendering of a :class:`~swarm_env.robots.world.RobotWorld` (pure: no file I/O).

The 3-D scene is drawn by PyBullet's TinyRenderer through
:meth:`RobotWorld.camera_image`, which works without a display. TinyRenderer does not draw
debug lines, so paths, markers and the text overlay are painted onto the returned image with
PIL, after projecting world points with the same view and projection matrices the renderer
used (:meth:`Camera.project`). The matrices are built here in numpy with the OpenGL
conventions PyBullet uses, so this module never touches the physics engine.

Camera presets (:data:`CAMERAS`, :func:`camera_preset`):

``"follow"``
    An oblique perspective (pitch -40 deg, looking north) that follows the swarm's
    center and zooms with its spread: as close as keeps every robot in view, so the
    chassis, nose plates and wheels show.
``"overview"``
    Top-down, fixed, framing the whole desired path and the swarm around it.

The overlay's text and line widths scale with the image height, so it stays legible from
320 x 240 to 1280 x 720.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageColor, ImageDraw

from swarm_env.errors import InvalidValueError
from swarm_env.output.overlay import draw_overlay
from swarm_env.validation import choice, finite_array, integer, number, positive_float

__all__ = ["CAMERAS", "Camera", "camera_preset", "overlay_scale", "render_frame"]


class Scene(Protocol):
    """What :func:`render_frame` needs of a world (e.g. a ``RobotWorld``): its camera image."""

    def camera_image(
        self, view_matrix: ArrayLike, projection_matrix: ArrayLike, width: int, height: int
    ) -> NDArray[np.uint8]: ...


#: Names of the camera presets (see the module docstring).
CAMERAS: tuple[str, ...] = ("follow", "overview")

#: A colour: a PIL colour string ("red", "#1f77b4") or an RGB(A) tuple of ints 0-255.
Color = str | Sequence[int]

_MARKER_RADIUS_PX = 4  # at 360 px image height; scaled with overlay_scale()
_PATH_WIDTH_PX = 2


def overlay_scale(height: int) -> float:
    """Size factor of text, markers and line widths for an image ``height`` px tall."""
    return max(0.75, height / 360.0)


@dataclass(frozen=True)
class Camera:
    """A perspective camera looking at a point on the ground.

    Parameters
    ----------
    target : (x, y), metres
        Ground point the camera looks at (image centre).
    distance : float, metres
        Distance from the eye to the target.
    pitch : float, degrees
        Elevation of the viewing direction; -90 looks straight down (top-down view).
    yaw : float, degrees
        Horizontal direction the camera faces. With the default 90 a top-down image has
        world +y up and +x to the right.
    fov : float, degrees
        Vertical field of view, in (0, 180).
    width, height : int, pixels
        Image size.
    near, far : float, metres
        Clipping planes, ``0 < near < far``; ``far`` must exceed ``distance`` to see the
        ground.

    Raises
    ------
    InvalidValueError
        If a field is out of range (the message names it and the range allowed).
    """

    target: tuple[float, float] = (0.0, 0.0)
    distance: float = 25.0
    pitch: float = -90.0
    yaw: float = 90.0
    fov: float = 45.0
    width: int = 480
    height: int = 360
    near: float = 0.1
    far: float = 100.0

    def __post_init__(self) -> None:
        target = finite_array("target", self.target).reshape(-1)
        if target.size != 2:
            raise InvalidValueError(f"target must be a finite (x, y) pair, got {self.target!r}")
        object.__setattr__(self, "target", (float(target[0]), float(target[1])))
        for name in ("width", "height"):
            object.__setattr__(self, name, integer(name, getattr(self, name), 1))
        for name, lo, hi, lo_open, hi_open in (
            ("distance", 0.0, math.inf, True, False),
            ("pitch", -90.0, 90.0, False, False),
            ("yaw", -math.inf, math.inf, False, False),
            ("fov", 0.0, 180.0, True, True),
            ("near", 0.0, math.inf, True, False),
        ):
            value = number(name, getattr(self, name), lo, hi, lo_open=lo_open, hi_open=hi_open)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "far", number("far", self.far, self.near, lo_open=True))

    @classmethod
    def framing(
        cls,
        center: ArrayLike,
        radius: float,
        *,
        margin: float = 0.5,
        width: int = 480,
        height: int = 360,
        fov: float = 45.0,
    ) -> Camera:
        """Top-down camera whose view contains a ground disc of ``radius + margin``.

        Parameters
        ----------
        center : (x, y), metres
            Disc centre (becomes the image centre).
        radius : float, metres
            Radius to show, e.g. 5 m circle + 4 m swarm spread = 9 m.
        margin : float, metres
            Extra border around the disc (>= 0).
        width, height : int, pixels
            Image size.
        fov : float, degrees
            Vertical field of view.

        Returns
        -------
        Camera
            Looking straight down from the distance at which the disc touches the shorter
            image side.

        Raises
        ------
        InvalidValueError
            If ``radius`` is not positive, ``margin`` is negative or ``fov`` is outside
            (0, 180).
        """
        radius = positive_float("radius", radius)
        margin = positive_float("margin", margin, allow_zero=True)
        fov = number("fov", fov, 0.0, 180.0, lo_open=True, hi_open=True)
        half_height = math.tan(math.radians(fov) / 2.0)  # visible half-height per metre
        half_extent = half_height * min(1.0, width / height)
        distance = (radius + margin) / half_extent
        x, y = np.asarray(center, dtype=float).reshape(2)
        return cls(
            target=(float(x), float(y)),
            distance=distance,
            pitch=-90.0,
            yaw=90.0,
            fov=fov,
            width=width,
            height=height,
            near=0.1,
            far=distance + 10.0,
        )

    @classmethod
    def follow(
        cls,
        center: ArrayLike,
        radius: float = 4.5,
        *,
        pitch: float = -40.0,
        yaw: float = 90.0,
        width: int = 480,
        height: int = 360,
        fov: float = 45.0,
    ) -> Camera:
        """Oblique perspective camera on a swarm (the ``"follow"`` preset).

        Parameters
        ----------
        center : (x, y), metres
            The swarm's center this frame.
        radius : float, metres
            Ground radius around ``center`` to keep in view (the robots' largest
            distance from their center plus a margin). The eye is ``1.8 radius`` from
            its target, which sits ``0.3 radius`` toward the camera from ``center`` so
            that the near side of the disc is in view too (a perspective from above shows
            less ground below its target than above it).
        pitch, yaw, fov : float, degrees
            As for :class:`Camera`.
        width, height : int, pixels
        """
        x, y = np.asarray(center, dtype=float).reshape(2)
        radius = max(float(radius), 1.0)
        distance = 1.8 * radius
        shift = 0.3 * radius
        yaw_rad = math.radians(yaw)
        return cls(
            target=(x - shift * math.cos(yaw_rad), y - shift * math.sin(yaw_rad)),
            distance=distance,
            pitch=pitch,
            yaw=yaw,
            fov=fov,
            width=width,
            height=height,
            near=0.1,
            far=distance + 60.0,
        )

    @functools.cached_property
    def _matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        view = self.view_matrix()
        proj = self.projection_matrix()
        return view, proj, proj @ view

    @property
    def eye(self) -> NDArray[np.float64]:
        """Eye position (3,), metres."""
        return np.array([*self.target, 0.0]) - self.distance * self._forward()

    def _forward(self) -> NDArray[np.float64]:
        pitch, yaw = math.radians(self.pitch), math.radians(self.yaw)
        return np.array(
            [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
        )

    def _up(self) -> NDArray[np.float64]:
        # Perpendicular to the view direction in its vertical plane: never parallel to it,
        # so a straight-down camera is well defined.
        pitch, yaw = math.radians(self.pitch), math.radians(self.yaw)
        return np.array(
            [-math.sin(pitch) * math.cos(yaw), -math.sin(pitch) * math.sin(yaw), math.cos(pitch)]
        )

    def view_matrix(self) -> NDArray[np.float64]:
        """World-to-eye matrix (4, 4) for column vectors (OpenGL ``lookAt``)."""
        f = self._forward()
        s = np.cross(f, self._up())
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        eye = self.eye
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ eye
        return m

    def projection_matrix(self) -> NDArray[np.float64]:
        """Eye-to-clip matrix (4, 4) (OpenGL ``gluPerspective``, vertical ``fov``)."""
        f = 1.0 / math.tan(math.radians(self.fov) / 2.0)
        aspect = self.width / self.height
        n, fa = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0] = f / aspect
        m[1, 1] = f
        m[2, 2] = (fa + n) / (n - fa)
        m[2, 3] = 2.0 * fa * n / (n - fa)
        m[3, 2] = -1.0
        return m

    def project(self, points: ArrayLike, z: float = 0.0) -> tuple[NDArray, NDArray]:
        """Pixel coordinates of world points.

        Parameters
        ----------
        points : (K, 2) or (K, 3) array, metres
            World points; 2-D points are placed at height ``z``.
        z : float, metres
            Height used for 2-D points.

        Returns
        -------
        pixels : (K, 2) float array
            ``(column, row)`` in pixels, origin at the top-left image corner, so the point
            lies in pixel ``(floor(column), floor(row))``.
        visible : (K,) bool array
            True for points in front of the camera (between the clipping planes).

        Raises
        ------
        ValueError
            If ``points`` is not (K, 2) or (K, 3).
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise InvalidValueError(
                f"points must be a (K, 2) or (K, 3) array, got shape {pts.shape}"
            )
        homogeneous = np.ones((pts.shape[0], 4))
        homogeneous[:, : pts.shape[1]] = pts
        if pts.shape[1] == 2:
            homogeneous[:, 2] = z
        clip = homogeneous @ self._matrices[2].T
        w = clip[:, 3]
        visible = (w > self.near) & (w < self.far)
        safe_w = np.where(visible, w, 1.0)  # avoid dividing by ~0 for points behind the eye
        pixels = np.empty((pts.shape[0], 2))
        pixels[:, 0] = (clip[:, 0] / safe_w + 1.0) * 0.5 * self.width
        pixels[:, 1] = (1.0 - clip[:, 1] / safe_w) * 0.5 * self.height
        return pixels, visible


def render_frame(
    world: Scene,
    camera: Camera,
    *,
    overlay: Mapping[str, str | float] | None = None,
    paths: Sequence[tuple[ArrayLike, Color]] | None = None,
    markers: Sequence[tuple[ArrayLike, Color]] | None = None,
    caption: str | None = None,
) -> NDArray[np.uint8]:
    """Render the world and draw paths, markers and a text overlay on top.

    Parameters
    ----------
    world : Scene
        Scene to render (its own physics client is used).
    camera : Camera
        View; also sets the image size.
    overlay : mapping of str to str or float, optional
        Lines ``"key = value"`` (floats with 4 significant digits) in a semi-transparent box
        in the top-left corner, e.g. ``{"t": 1.5, "T": 10.0, "J": 3.2, "max|u|": 0.8}``.
    paths : sequence of ``(points, color)``, optional
        Polylines on the ground; ``points`` is a (K, 2) array in metres (e.g. the desired
        centre circle, the actual centre trail). A third tuple element sets the line width
        in pixels (default 2).
    markers : sequence of ``((x, y), color)``, optional
        Filled dots (radius 4 px at 360 px height) at ground points, metres; a third
        element ``"ring"`` draws an open circle instead.
    caption : str, optional
        One line of text in a box at the bottom-left corner (e.g. a legend).

    Paths and markers are painted on the ground: pixels that show a robot (the
    renderer's segmentation) are kept, so robots stay in front of them.

    Returns
    -------
    (height, width, 3) uint8 array
        New RGB image.

    Raises
    ------
    ValueError
        On malformed paths, markers or colours.
    RuntimeError
        If the world is closed.
    """
    view, proj, _ = camera._matrices
    image = world.camera_image(view, proj, camera.width, camera.height)
    scale = overlay_scale(camera.height)
    out = image
    if paths or markers:
        out = _draw_ground(image, camera, paths or (), markers or (), scale)
    if overlay or caption:
        out = out if out is not image else image.copy()
        draw_overlay(out, overlay or {}, scale, caption)
    return out


def _draw_ground(
    image: NDArray[np.uint8],
    camera: Camera,
    paths: Sequence[tuple[ArrayLike, Color]],
    markers: Sequence[tuple[ArrayLike, Color]],
    scale: float,
) -> NDArray[np.uint8]:
    """Paths and markers painted on the ground of ``image`` (a new array), under the robots.

    The ground renders in one flat colour (a plane under a directional light, no
    shadows): every pixel of another colour shows a robot and is kept.
    """
    canvas = Image.fromarray(image)
    draw = ImageDraw.Draw(canvas)
    for index, entry in enumerate(paths):
        if not 2 <= len(entry) <= 3:
            raise InvalidValueError(
                f"paths[{index}] must be (points, color[, width]), got {entry!r}"
            )
        points = np.asarray(entry[0], dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise InvalidValueError(
                f"paths[{index}] points must be (K, 2), got shape {points.shape}"
            )
        fill = _color(entry[1], f"paths[{index}] color")
        width = int(entry[2]) if len(entry) == 3 else _PATH_WIDTH_PX
        width = max(1, round(width * scale))
        pixels, visible = camera.project(points)
        for run in _visible_runs(pixels, visible):
            if len(run) >= 4:
                draw.line(run, fill=fill, width=width)
    for index, entry in enumerate(markers):
        if len(entry) not in (2, 3):
            raise InvalidValueError(
                f"markers[{index}] must be ((x, y), color[, 'ring']), got {entry!r}"
            )
        ring = len(entry) == 3 and entry[2] == "ring"
        point = np.asarray(entry[0], dtype=float).reshape(-1)
        if point.shape != (2,):
            raise InvalidValueError(f"markers[{index}] position must be (x, y), got {entry[0]!r}")
        fill = _color(entry[1], f"markers[{index}] color")
        pixels, visible = camera.project(point[None, :])
        if visible[0]:
            cx, cy = pixels[0]
            r = _MARKER_RADIUS_PX * scale
            box = (cx - r, cy - r, cx + r, cy + r)
            if ring:
                draw.ellipse(box, outline=fill, width=max(2, round(2 * scale)))
            else:
                draw.ellipse(box, fill=fill, outline=(0, 0, 0))
    out = np.array(canvas, dtype=np.uint8)
    ground = _ground_color(image)
    robots = image[:, :, 0] != ground[0]
    robots |= image[:, :, 1] != ground[1]
    robots |= image[:, :, 2] != ground[2]
    keep = np.flatnonzero(robots)
    out.reshape(-1, 3)[keep] = image.reshape(-1, 3)[keep]
    return out


def _ground_color(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The ground's colour: the most common of the four corner pixels."""
    corners = image[[0, 0, -1, -1], [0, -1, 0, -1]]
    same = (corners[:, None, :] == corners[None, :, :]).all(axis=2).sum(axis=1)
    return corners[int(np.argmax(same))]


def _visible_runs(pixels: NDArray, visible: NDArray) -> list[list[float]]:
    """Split a projected polyline into runs of consecutive visible points (flat x, y lists)."""
    if visible.all():
        return [pixels.ravel().tolist()]
    cuts = np.flatnonzero(np.diff(visible.astype(np.int8))) + 1
    return [
        chunk.ravel().tolist()
        for chunk, ok in zip(np.split(pixels, cuts), np.split(visible, cuts), strict=True)
        if ok[0]
    ]


def _color(value: Color, what: str) -> tuple[int, ...]:
    """Normalise a colour to an RGB(A) tuple of ints 0-255, or raise ValueError."""
    if isinstance(value, str):
        try:
            return tuple(ImageColor.getrgb(value))
        except ValueError:
            raise InvalidValueError(
                f"{what}: unknown colour {value!r}; allowed: a PIL colour name or '#rrggbb'"
            ) from None
    try:
        rgb = tuple(int(c) for c in value)
    except (TypeError, ValueError):
        raise InvalidValueError(
            f"{what} must be a colour string or RGB ints, got {value!r}"
        ) from None
    if len(rgb) not in (3, 4) or not all(0 <= c <= 255 for c in rgb):
        raise InvalidValueError(f"{what} must be 3 or 4 ints in 0..255, got {value!r}")
    return rgb


def camera_preset(
    name: str,
    *,
    center: ArrayLike,
    view_radius: float,
    width: int = 480,
    height: int = 360,
    origin: ArrayLike = (0.0, 0.0),
    spread: float = 4.5,
) -> Camera:
    """The camera of a preset for one frame.

    Parameters
    ----------
    name : {"follow", "overview"}
        See :data:`CAMERAS` and the module docstring.
    center : (x, y), metres
        The swarm's center this frame (the ``"follow"`` camera looks at it).
    view_radius : float, metres
        Radius around ``origin`` that the ``"overview"`` shows.
    spread : float, metres
        Radius around ``center`` that the ``"follow"`` camera keeps in view.
    width, height : int, pixels
    origin : (x, y), metres
        Center of the ``"overview"`` (the desired path's center).

    Raises
    ------
    InvalidValueError
        For an unknown preset name (the message lists the presets).
    """
    choice("camera", name, CAMERAS)
    if name == "overview":
        return Camera.framing(origin, view_radius, width=width, height=height)
    return Camera.follow(center, spread, width=width, height=height)
