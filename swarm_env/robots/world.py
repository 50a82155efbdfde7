"""PyBullet world of N differential-drive robots on a plane.

This is the only module of swarm_env that talks to PyBullet. Every world owns its own physics
client (``p.DIRECT`` unless ``gui=True``) and passes ``physicsClientId`` on every call, so
several worlds can live in one process without interfering.

Copies and pickles of a world get their own physics client: the engine's full state is
saved with ``saveBullet`` and restored into a freshly built world, which then steps
exactly like the original (the engine runs with ``deterministicOverlappingPairs``, so
the restored contact pairs are processed in the same order).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import pybullet_data
from numpy.typing import ArrayLike, NDArray

from swarm_env.errors import (
    CallOrderError,
    DisplayUnavailableError,
    InvalidValueError,
    NotCopyableError,
    SimulationError,
)
from swarm_env.robots.model import LEFT_WHEEL_JOINT, RIGHT_WHEEL_JOINT, RobotModel
from swarm_env.robots.state import GROUND_RGBA, ROBOT_COLORS, RobotState, display_available
from swarm_env.validation import finite_array, integer

__all__ = ["ROBOT_COLORS", "RobotState", "RobotWorld", "display_available"]

FloatArray = NDArray[np.float64]

GRAVITY = 9.81  # m/s^2


class RobotWorld:
    """N differential-drive robots simulated by PyBullet.

    Parameters
    ----------
    num_robots : int
        Number of robots N (>= 1).
    physics_hz : int, default 240
        Physics rate, steps per second (the time step is ``1 / physics_hz``).
    robot : RobotModel, optional
        Robot to load; default :meth:`RobotModel.from_urdf` (the packaged URDF).
    gui : bool, default False
        Open PyBullet's GUI instead of the headless ``DIRECT`` engine (needs a display).
    seed : int, optional
        Seed of :attr:`rng`, a numpy Generator owned by the world for callers that need
        randomness (e.g. start poses). PyBullet's stepping itself is deterministic.

    Raises
    ------
    ValueError
        If ``num_robots`` or ``physics_hz`` is not a positive int, or the robot has no URDF.
    RuntimeError
        If the wheel joints are missing from the loaded robot.

    Attributes
    ----------
    robot : RobotModel
        Parameters of the loaded robot (from its URDF).
    num_robots, physics_hz : int
        As given.
    dt : float
        Physics time step ``1 / physics_hz``, seconds.
    rng : numpy.random.Generator
        Seeded by ``seed``.

    Notes
    -----
    Robots are created in a row at ``(2 i, 0)`` facing +x; call :meth:`reset` to place
    them. Wheels run in ``VELOCITY_CONTROL`` with the torque from the URDF's ``<limit
    effort>``. The casters are fixed joints (no motor to disable) with low friction set in
    the URDF. Inertias come from the URDF (``URDF_USE_INERTIA_FROM_FILE``). Bullet's default
    velocity damping (an air-drag-like 0.04 linear + quadratic term) is switched off. The
    ground is pybullet_data's ``plane.urdf`` (friction 1.0) with its checker texture removed.
    """

    def __init__(
        self,
        num_robots: int,
        *,
        physics_hz: int = 240,
        robot: RobotModel | None = None,
        gui: bool = False,
        seed: int | None = None,
    ) -> None:
        self._client: int | None = None  # set first so close()/__del__ work if we fail
        integer("num_robots", num_robots, 1)
        integer("physics_hz", physics_hz, 1)
        self.robot = RobotModel.from_urdf() if robot is None else robot
        if self.robot.urdf_path is None:
            raise InvalidValueError("robot.urdf_path is None; RobotWorld needs a URDF to load")
        self.num_robots = int(num_robots)
        self.physics_hz = int(physics_hz)
        self.dt = 1.0 / self.physics_hz
        self.rng = np.random.default_rng(seed)
        self.gui = bool(gui)
        self._steps = 0
        self.halted: tuple[int, ...] = ()  # robots whose motors are off (:meth:`halt`)
        self._factors = (np.ones(self.num_robots), np.ones(self.num_robots))  # friction, mass
        self._colors = tuple(ROBOT_COLORS[i % len(ROBOT_COLORS)] for i in range(self.num_robots))
        self._connect()

    def _connect(self) -> None:
        if self.gui and not display_available():
            # PyBullet ends the whole process when its GUI finds no X server: refuse first.
            raise DisplayUnavailableError(
                f"gui=True (render_mode='human') needs a display, but DISPLAY="
                f"{os.environ.get('DISPLAY')!r} reaches no X server; run under "
                "`xvfb-run -a` (Debian package xvfb) or use the headless default"
            )
        client = p.connect(p.GUI if self.gui else p.DIRECT)
        if client < 0:
            raise SimulationError("could not connect to a PyBullet physics server")
        self._client = client
        try:
            self._build(Path(self.robot.urdf_path))
        except BaseException:
            self.close()
            raise

    def _build(self, urdf: Path) -> None:
        cid = self._client
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        # Contact pairs in a fixed order: a world restored from a saved state (a copy,
        # an unpickled env) then steps bit for bit like the original.
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        if self.gui:  # no side panels; no drawing while the bodies load
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
        self._plane = p.loadURDF(
            str(Path(pybullet_data.getDataPath()) / "plane.urdf"), physicsClientId=cid
        )
        # Drop the checker texture: a plain ground keeps robot colours unambiguous.
        p.changeVisualShape(
            self._plane, -1, textureUniqueId=-1, rgbaColor=GROUND_RGBA, physicsClientId=cid
        )
        self._spawn_z = self.robot.wheel_radius  # the URDF puts the base origin on the axle
        self._bodies: list[int] = []
        for i in range(self.num_robots):
            body = p.loadURDF(
                str(urdf),
                basePosition=(2.0 * i, 0.0, self._spawn_z),
                flags=p.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=cid,
            )
            self._bodies.append(body)
            red, green, blue = self._colors[i]
            p.changeVisualShape(
                body, -1, rgbaColor=(red / 255, green / 255, blue / 255, 1.0), physicsClientId=cid
            )

        # Same URDF for every robot: look up the joints once on the first body.
        names = {}
        for j in range(p.getNumJoints(self._bodies[0], physicsClientId=cid)):
            info = p.getJointInfo(self._bodies[0], j, physicsClientId=cid)
            names[info[1].decode()] = (j, info)
        missing = [n for n in (LEFT_WHEEL_JOINT, RIGHT_WHEEL_JOINT) if n not in names]
        if missing:
            raise SimulationError(f"{urdf}: joints {missing} not found; joints: {sorted(names)}")
        self._wheels = [names[LEFT_WHEEL_JOINT][0], names[RIGHT_WHEEL_JOINT][0]]
        first = self._bodies[0]  # each link's URDF mass, friction and inertia (set_dynamics)
        self._urdf_dynamics = {j: p.getDynamicsInfo(first, j, physicsClientId=cid)
                               for j in [-1, *(j for j, _ in names.values())]}  # fmt: skip
        # Motor torque limit from the URDF's <limit effort> (PyBullet's jointMaxForce).
        self._wheel_force = [names[LEFT_WHEEL_JOINT][1][10], names[RIGHT_WHEEL_JOINT][1][10]]
        if min(self._wheel_force) <= 0.0:
            raise SimulationError(f"{urdf}: wheel joints need a positive <limit effort>")
        motorised = [
            j
            for j, info in names.values()
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC) and j not in self._wheels
        ]
        for body in self._bodies:
            # Bullet's default damping (0.04, linear + quadratic in speed) acts like air drag:
            # at 9 m/s it costs 2 N m per wheel and, acting at the centre of mass, pitches the
            # robot onto its caster and unloads the wheels. The model has no drag: turn it off.
            p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
            # PyBullet gives revolute joints a default velocity motor; switch off any that are
            # not wheels (the packaged robot has none: its casters are fixed joints).
            for j in motorised:
                p.setJointMotorControl2(
                    body, j, p.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0, physicsClientId=cid
                )
        self.set_wheel_speeds(np.zeros(self.num_robots), np.zeros(self.num_robots))
        self._initial_state = p.saveState(physicsClientId=cid)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)

    # ------------------------------------------------------------------ properties
    @property
    def client_id(self) -> int:
        """PyBullet physics client id of this world.

        Raises
        ------
        RuntimeError
            If the world is closed.
        """
        return self._cid()

    @property
    def body_ids(self) -> tuple[int, ...]:
        """PyBullet body ids of the robots, in robot order."""
        return tuple(self._bodies)

    @property
    def robot_colors(self) -> tuple[tuple[int, int, int], ...]:
        """Chassis colour of each robot, RGB 0-255, in robot order."""
        return self._colors

    @property
    def time(self) -> float:
        """Simulated time since creation or the last :meth:`reset`, seconds."""
        return self._steps * self.dt

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._client is None

    # ------------------------------------------------------------------ control
    def substeps(self, control_period: float) -> int:
        """Number of physics steps in one control period.

        Parameters
        ----------
        control_period : float, seconds
            Must be a positive integer multiple of ``1 / physics_hz`` (tolerance 1e-9 s).

        Returns ``control_period * physics_hz``; raises ``InvalidValueError`` if the period
        is not positive or not a multiple of the physics step.
        """
        try:
            period = float(control_period)
        except (TypeError, ValueError):
            raise InvalidValueError(
                f"control_period must be a number, got {control_period!r}"
            ) from None
        if not math.isfinite(period) or period <= 0.0:
            raise InvalidValueError(f"control_period must be positive, got {control_period!r}")
        n = round(period * self.physics_hz)
        if n < 1 or abs(n / self.physics_hz - period) > 1e-9:
            raise InvalidValueError(
                f"control_period {period!r} s is not an integer multiple of the physics step "
                f"1/{self.physics_hz} s; allowed: k/{self.physics_hz} s for integer k >= 1"
            )
        return int(n)

    def reset(
        self,
        positions: ArrayLike,
        headings: ArrayLike,
        *,
        speeds: ArrayLike | None = None,
        yaw_rates: ArrayLike | None = None,
    ) -> None:
        """Place the robots and restart the clock.

        Parameters
        ----------
        positions : (N, 2) array, metres
            Base positions on the ground.
        headings : (N,) array, radians
            Yaw angles.
        speeds : (N,) array, m/s, optional
            Initial forward speeds; default 0 (at rest).
        yaw_rates : (N,) array, rad/s, optional
            Initial yaw rates; default 0.

        Notes
        -----
        With ``speeds``/``yaw_rates`` the bodies, the wheel joints and the motor targets all
        start consistent with rolling without slip, so a reference that is already moving
        (e.g. the circle at 5 m/s) can be tracked from t = 0. Starting at rest under such a
        reference asks for more grip than the tyres have and the robot skids.

        Raises
        ------
        ValueError
            On wrong shapes or non-finite values, or initial motion beyond the wheel limit.
        """
        cid = self._cid()
        n = self.num_robots
        xy = finite_array("positions", positions, (n, 2))
        yaw = finite_array("headings", headings, (n,))
        v = np.zeros(n) if speeds is None else finite_array("speeds", speeds, (n,))
        w = np.zeros(n) if yaw_rates is None else finite_array("yaw_rates", yaw_rates, (n,))
        half = 0.5 * self.robot.axle_length
        wheel = np.stack(((v - w * half), (v + w * half)), axis=1) / self.robot.wheel_radius
        if np.any(np.abs(wheel) > self.robot.max_wheel_speed):
            raise InvalidValueError(
                f"speeds/yaw_rates need wheel speeds up to {np.abs(wheel).max():.1f} rad/s; "
                f"allowed: |wheel speed| <= max_wheel_speed = {self.robot.max_wheel_speed} rad/s"
            )
        for i, body in enumerate(self._bodies):
            quat = (0.0, 0.0, math.sin(0.5 * yaw[i]), math.cos(0.5 * yaw[i]))
            pos = (float(xy[i, 0]), float(xy[i, 1]), self._spawn_z)
            lin = (float(v[i] * math.cos(yaw[i])), float(v[i] * math.sin(yaw[i])), 0.0)
            p.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=cid)
            p.resetBaseVelocity(body, lin, (0.0, 0.0, float(w[i])), physicsClientId=cid)
            for j, rate in zip(self._wheels, wheel[i], strict=True):
                p.resetJointState(body, j, 0.0, float(rate), physicsClientId=cid)
        self.set_wheel_speeds(wheel[:, 0], wheel[:, 1])
        self._steps = 0

    def restart(self) -> None:
        """Return the engine to the state right after construction (bodies, solver caches).

        A world that is restarted and then :meth:`reset` steps exactly like a new one,
        without the cost of connecting a new physics client (or reopening a GUI window).
        """
        p.restoreState(stateId=self._initial_state, physicsClientId=self._cid())
        self.halted = ()
        self.set_dynamics()
        self.set_wheel_speeds(np.zeros(self.num_robots), np.zeros(self.num_robots))
        self._steps = 0

    def set_dynamics(self, friction: ArrayLike | None = None, mass: ArrayLike | None = None):
        """Scale each robot's tyre friction, and its links' masses and inertias, by (N,) factors
        > 0 relative to the URDF (None: all 1; the motor torque stays); else InvalidValueError."""
        cid, n = self._cid(), self.num_robots
        f, m = (np.ones(n) if g is None else finite_array(k, g, (n,)) for k, g in
                (("friction", friction), ("mass", mass)))  # fmt: skip
        if min(f.min(), m.min()) <= 0.0:
            raise InvalidValueError(f"factors must be > 0, got {f.tolist()} and {m.tolist()}")
        base, change = self._urdf_dynamics, p.changeDynamics
        links = tuple(base)
        for i, body in enumerate(self._bodies):
            for j in self._wheels if f[i] != self._factors[0][i] else ():
                change(body, j, lateralFriction=base[j][1] * f[i], physicsClientId=cid)
            for j in links if m[i] != self._factors[1][i] else ():
                change(body, j, mass=base[j][0] * m[i], physicsClientId=cid,
                       localInertiaDiagonal=[c * m[i] for c in base[j][2]])  # fmt: skip
        self._factors = (f, m)

    def halt(self, index: int) -> None:
        """Stop robot ``index`` dead (base and wheels set at rest) and switch its motors
        off for good: later :meth:`drive` calls leave it alone (:attr:`halted`)."""
        cid, i = self._cid(), integer("index", index, 0, self.num_robots - 1)
        body = self._bodies[i]
        p.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=cid)
        for j in self._wheels:  # (the angle of a spherical wheel does not matter)
            p.resetJointState(body, j, 0.0, 0.0, physicsClientId=cid)
        self.halted = tuple(sorted({*self.halted, i}))
        self._motors_off()

    def _motors_off(self) -> None:
        for i in self.halted:
            p.setJointMotorControlArray(self._bodies[i], self._wheels, p.VELOCITY_CONTROL,
                targetVelocities=(0, 0), forces=(0, 0), physicsClientId=self._cid())  # fmt: skip

    def follow_camera(
        self, target: ArrayLike, *, distance: float, yaw: float, pitch: float
    ) -> None:
        """Point the GUI's camera at ``target`` (x, y) m (no effect without a GUI).

        ``yaw`` and ``pitch`` in degrees with the conventions of
        :class:`swarm_env.output.render.Camera`.
        """
        if not self.gui:
            return
        x, y = (float(c) for c in np.asarray(target, dtype=float).reshape(2))
        # PyBullet's debug camera yaw is measured from -y: ours (the facing direction
        # from +x) minus 90 degrees.
        p.resetDebugVisualizerCamera(
            distance, yaw - 90.0, pitch, (x, y, 0.0), physicsClientId=self._cid()
        )

    def set_wheel_speeds(self, left: ArrayLike, right: ArrayLike) -> None:
        """Set the wheel motor targets (held until the next call).

        Parameters
        ----------
        left, right : (N,) arrays, rad/s
            Wheel angular speeds; positive drives forward. Values beyond the URDF velocity
            limit are clipped to it (the motor cannot go faster); use
            :meth:`swarm_env.robots.tracking.DFLTracker.wheel_speeds` to saturate without
            distorting the path.

        Raises
        ------
        ValueError
            On wrong shapes or non-finite values.
        """
        limit = self.robot.max_wheel_speed
        wl = np.clip(finite_array("left", left, (self.num_robots,)), -limit, limit)
        wr = np.clip(finite_array("right", right, (self.num_robots,)), -limit, limit)
        self.drive(wl, wr)

    def drive(self, left: NDArray[np.float64], right: NDArray[np.float64]) -> None:
        """Set the wheel motor targets without checks (the inner loop's fast path).

        Parameters
        ----------
        left, right : (N,) float arrays, rad/s
            Finite and within ``max_wheel_speed`` (the caller guarantees it, e.g.
            :meth:`~swarm_env.robots.tracking.DFLTracker.wheel_speeds`); one PyBullet
            call per robot, both wheels at once.
        """
        cid = self._cid()
        control = p.setJointMotorControlArray
        wheels, forces, mode = self._wheels, self._wheel_force, p.VELOCITY_CONTROL
        self._targets = (left, right)  # re-applied after a restore (see __setstate__)
        items = zip(self._bodies, left.tolist(), right.tolist(), strict=True)
        if self.halted:  # a failed robot's motors stay off
            items = [item for k, item in enumerate(items) if k not in self.halted]
        for body, wl, wr in items:
            control(
                body, wheels, mode, targetVelocities=(wl, wr), forces=forces, physicsClientId=cid
            )

    def measure(self) -> RobotState:
        """Current planar state of all robots, read with the fewest calls (two per robot).

        The same numbers as :meth:`state`, assembled with one array conversion.
        """
        cid = self._cid()
        pose = p.getBasePositionAndOrientation
        vel = p.getBaseVelocity
        rows = []
        for body in self._bodies:
            xyz, q = pose(body, physicsClientId=cid)
            lin, ang = vel(body, physicsClientId=cid)
            rows.append(xyz + q + lin + ang)
        a = np.array(rows)
        qx, qy, qz, qw = a[:, 3], a[:, 4], a[:, 5], a[:, 6]
        heading = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return RobotState(a[:, 0:2], heading, a[:, 7:9], a[:, 12].copy())

    def positions(self) -> np.ndarray:
        """(N, 2) robot positions, m: one call per robot (for checks between tracker steps)."""
        cid = self._cid()
        pose = p.getBasePositionAndOrientation
        return np.array([pose(body, physicsClientId=cid)[0][:2] for body in self._bodies])

    def step(self, n: int = 1) -> None:
        """Advance the simulation by ``n`` physics steps of ``1 / physics_hz`` seconds.

        Raises
        ------
        ValueError
            If ``n`` is not a positive int.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidValueError(f"n must be a positive int, got {n!r}")
        cid = self._cid()
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=cid)
        self._steps += int(n)

    def state(self) -> RobotState:
        """Current planar state of all robots (new arrays owned by the caller): :meth:`measure`."""
        return self.measure()

    # ------------------------------------------------------------------ rendering
    def camera_image(
        self,
        view_matrix: ArrayLike,
        projection_matrix: ArrayLike,
        width: int,
        height: int,
    ) -> NDArray[np.uint8]:
        """Render the scene with PyBullet's TinyRenderer (works headless).

        Parameters
        ----------
        view_matrix, projection_matrix : (4, 4) arrays
            OpenGL-convention matrices acting on column vectors (world -> eye -> clip), as
            built by :mod:`swarm_env.output.render`.
        width, height : int
            Image size, pixels.

        Returns
        -------
        (height, width, 3) uint8 array
            RGB image, row 0 at the top.

        Raises
        ------
        ValueError
            On non-(4, 4) matrices or non-positive sizes.
        """
        cid = self._cid()
        view = finite_array("view_matrix", view_matrix, (4, 4))
        proj = finite_array("projection_matrix", projection_matrix, (4, 4))
        w = integer("width", width, 1)
        h = integer("height", height, 1)
        # PyBullet takes the 16 entries in column-major order.
        _, _, rgba, _, _ = p.getCameraImage(
            w,
            h,
            viewMatrix=view.flatten(order="F").tolist(),
            projectionMatrix=proj.flatten(order="F").tolist(),
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            shadow=0,
            lightDirection=(0.3, -0.4, 1.0),
            lightAmbientCoeff=0.7,
            lightDiffuseCoeff=0.35,
            lightSpecularCoeff=0.0,
            physicsClientId=cid,
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(image[:, :, :3])

    # ------------------------------------------------------------------ copies
    def __getstate__(self) -> dict[str, Any]:
        """The world's parameters and the engine's full state (``saveBullet`` bytes).

        Raises
        ------
        NotCopyableError
            For a GUI world: a second window on the same scene cannot be opened.
        """
        if self.gui:
            raise NotCopyableError(
                "a RobotWorld with gui=True cannot be copied or pickled: PyBullet allows one "
                "GUI window per process; copy a headless world (gui=False) instead"
            )
        state = {k: v for k, v in self.__dict__.items() if k not in ("_client", "_bodies")}
        state["_bullet"] = None
        if self._client is not None:
            fd, path = tempfile.mkstemp(suffix=".bullet")
            os.close(fd)
            try:
                p.saveBullet(path, physicsClientId=self._client)
                state["_bullet"] = Path(path).read_bytes()
            finally:
                os.unlink(path)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """A new physics client with the saved engine state restored into it."""
        bullet = state.pop("_bullet")
        self.__dict__.update(state)
        self._client = None
        self._bodies = []
        if bullet is None:
            return  # the original was closed
        self._connect()
        fd, path = tempfile.mkstemp(suffix=".bullet")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(bullet)
            p.restoreState(fileName=path, physicsClientId=self._client)
        finally:
            os.unlink(path)
        self.drive(*state["_targets"])  # motor targets are not part of the saved state
        factors, self._factors = self._factors, (np.ones(self.num_robots),) * 2
        self.set_dynamics(*factors)  # nor are friction and mass: set them on the new bodies
        self._motors_off()

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect the physics client. Safe to call more than once."""
        client, self._client = self._client, None
        if client is None:
            return
        try:
            if p.getConnectionInfo(physicsClientId=client)["isConnected"]:
                p.disconnect(physicsClientId=client)
        except p.error:  # already gone (e.g. the server was shut down elsewhere)
            pass

    def __enter__(self) -> RobotWorld:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be torn down
            pass

    def __repr__(self) -> str:
        status = "closed" if self.closed else f"client {self._client}"
        return f"RobotWorld(num_robots={self.num_robots}, physics_hz={self.physics_hz}, {status})"

    def _cid(self) -> int:
        if self._client is None:
            raise CallOrderError("RobotWorld is closed")
        return self._client
