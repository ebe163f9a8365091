"""Turn the global data system's histories and records into one Rerun recording, batch by batch.

:class:`Recorder` is the viewer's logging side, independent of processes: it is given blocks of ring
samples (``hist.hw``, ``hist.sp``, ``hist.servo``, numpy structured arrays as read by
:meth:`~nasrem.gds.ring.RingReader.read_new`) and snapshots of records, and logs them with Rerun's
columnar API (``send_columns`` with one :class:`rerun.TimeColumn` per timeline), so a block of a
hundred servo cycles costs one call per entity, not a hundred.

Every sample is logged on three timelines:

* ``servo_cycle`` (sequence): the base tick of the sample (the executor's cycle for ``hist.servo``),
* ``sim_time`` (duration): the simulated arm's time (``tick × servo period`` where the ring has none),
* ``wall_time`` (timestamp): in real time the sample's own ``t_sample_ns`` (CLOCK_MONOTONIC,
  shifted to Unix time once at start), joined by tick for ``hist.sp`` and ``hist.servo``; in lockstep,
  where samples carry simulated time only, the time the viewer read them (interpolated over a block).

Every servo cycle is logged for the time series (one row per ``hist.servo`` sample on
``joints/j*/position``, the count the tests check). The 3D scene is decimated: the arm (line strip
through the link frame origins from the world model's forward kinematics), the tool frame and the
wrist wrench arrows every ``every_3d_ticks``, the tool paths every ``path_every_ticks``.

Entity paths are defined in :mod:`nasrem.viewer.blueprint`. Units: rad, rad/s, N m, m, N; the
runtime plots µs; the WM ages ms.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from nasrem.description.environment import EnvironmentObject
from nasrem.gds.status import Status
from nasrem.interfaces.recording import Recording
from nasrem.interfaces.vocabulary import CZ_NAMES, DRIVE_BRAKING, SUPPORT_NAMES, HoldReason, Mode
from nasrem.runtime.stats import NodeState, percentiles_from_histogram
from nasrem.viewer import blueprint as bp
from nasrem.viewer.meshes import link_meshes
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
from nasrem.wm.representations import matrix_to_quat
from nasrem.wm.robot import Robot

_SCALARS = rr.Scalars.descriptor_scalars()
# Descriptors of the 3D components, for building columns directly (several times cheaper than the
# archetypes' ``columns()`` helpers, which validate every field in Python).
_POSITIONS = rr.Points3D.descriptor_positions()
_STRIPS = rr.LineStrips3D.descriptor_strips()
_ORIGINS = rr.Arrows3D.descriptor_origins()
_VECTORS = rr.Arrows3D.descriptor_vectors()
_TRANSLATION = rr.Transform3D.descriptor_translation()
_MAT3X3 = rr.Transform3D.descriptor_mat3x3()
_TABLE = 1 << 17  # tick-indexed join tables (2 minutes at 1 kHz; the rings hold 65 s)

# Colours [r, g, b] of the series and the scene.
C_DESIRED = [255, 153, 0]
C_MEASURED = [31, 119, 180]
C_RAW = [170, 170, 170]
C_FILTERED = [31, 119, 180]
C_TRUE = [44, 160, 44]
C_LIMIT = [214, 39, 40]
C_DEMAND = [148, 103, 189]
C_AVOID = [140, 86, 75]
C_XYZ = [[214, 39, 40], [44, 160, 44], [31, 119, 180]]
C_ARM = [70, 80, 100]
C_MESH = [150, 160, 185]
C_ARM_DESIRED = [255, 153, 0, 110]
C_FORCE = [255, 60, 60]
C_MOMENT = [60, 200, 255]
C_OBSTACLE = [220, 80, 80, 150]
C_INFLUENCE = [220, 80, 80, 50]
C_ENVIRONMENT = [150, 120, 90, 200]

_LEVEL_INFO, _LEVEL_WARN, _LEVEL_ERROR = "INFO", "WARN", "ERROR"


def _scalars(values: np.ndarray) -> list[rr.ComponentColumn]:
    """A ``Scalars`` column: one row per entry of a 1-D array, or one row of k series per row of (n, k)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.ndim == 1:
        return [rr.ComponentColumn(_SCALARS, rr.components.ScalarBatch(v))]
    n, k = v.shape
    return [rr.ComponentColumn(_SCALARS, rr.components.ScalarBatch(v.reshape(-1)), lengths=np.full(n, k))]


def _points(p: np.ndarray, per_row: int = 1) -> list[rr.ComponentColumn]:
    """``Points3D`` positions: ``per_row`` consecutive points of ``p`` (k, 3) per row."""
    batch = rr.components.Position3DBatch(np.ascontiguousarray(p, dtype=np.float32))
    if per_row == 1:
        return [rr.ComponentColumn(_POSITIONS, batch)]
    return [rr.ComponentColumn(_POSITIONS, batch, lengths=np.full(len(p) // per_row, per_row))]


def _strips(s: np.ndarray) -> list[rr.ComponentColumn]:
    """``LineStrips3D``: one strip per row from (m, points, 3)."""
    return [rr.ComponentColumn(_STRIPS, rr.components.LineStrip3DBatch(list(np.asarray(s, dtype=np.float32))))]


def _arrows(origins: np.ndarray, vectors: np.ndarray) -> list[rr.ComponentColumn]:
    """``Arrows3D``: one arrow per row."""
    return [
        rr.ComponentColumn(_ORIGINS, rr.components.Position3DBatch(np.ascontiguousarray(origins, dtype=np.float32))),
        rr.ComponentColumn(_VECTORS, rr.components.Vector3DBatch(np.ascontiguousarray(vectors, dtype=np.float32))),
    ]


def _poses(T: np.ndarray) -> list[rr.ComponentColumn]:
    """``Transform3D`` (translation and rotation matrix) per row from (m, 4, 4)."""
    return [
        rr.ComponentColumn(_TRANSLATION, rr.components.Translation3DBatch(np.ascontiguousarray(T[:, :3, 3]))),
        rr.ComponentColumn(_MAT3X3, rr.components.TransformMat3x3Batch(np.ascontiguousarray(T[:, :3, :3]))),
    ]


def _times(ticks: np.ndarray, sim_ns: np.ndarray, wall_ns: np.ndarray) -> list[rr.TimeColumn]:
    """The three time columns of a block of samples."""
    return [
        rr.TimeColumn("servo_cycle", sequence=np.ascontiguousarray(ticks, dtype=np.int64)),
        rr.TimeColumn("sim_time", duration=np.ascontiguousarray(sim_ns, dtype=np.int64).astype("timedelta64[ns]")),
        rr.TimeColumn("wall_time", timestamp=np.ascontiguousarray(wall_ns, dtype=np.int64).astype("datetime64[ns]")),
    ]


def _inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _decimate(ticks: np.ndarray, every: int, last_bucket: int) -> tuple[np.ndarray, int]:
    """Indices of the first sample in each new ``every``-tick bucket, and the last bucket seen."""
    if ticks.size == 0:
        return np.zeros(0, dtype=np.intp), last_bucket
    b = ticks // every
    prev = np.empty_like(b)
    prev[0] = last_bucket
    prev[1:] = b[:-1]
    return np.flatnonzero(b != prev), int(b[-1])


def _falling_edges(flag: np.ndarray, last: bool) -> np.ndarray:
    """Indices where a boolean column turns False (``last``: its value before the block)."""
    prev = np.empty(len(flag), dtype=bool)
    if len(flag):
        prev[0] = last
        prev[1:] = flag[:-1]
    return np.flatnonzero(prev & ~flag)


class _FallingEdgeEvents:
    """A warning on the timeline when a boolean column turns False, at most one per ``interval`` ticks.

    The column's last value and the last warning's tick carry over from block to block.
    """

    def __init__(self, message: str, interval_ticks: int) -> None:
        self.message = message
        self.interval = interval_ticks
        self.ok = True
        self.last_event_tick = -(1 << 62)

    def feed(self, ok: np.ndarray, ticks: np.ndarray, event: Callable[[int, str, str], None]) -> None:
        """Scan one block (``ok`` and ``ticks`` of equal length, at least one row)."""
        for k in _falling_edges(ok, self.ok):
            t = int(ticks[k])
            if t - self.last_event_tick >= self.interval:
                self.last_event_tick = t
                event(t, self.message, _LEVEL_WARN)
        self.ok = bool(ok[-1])


def mode_text(mode: int, reason: int) -> str:
    """``RUNNING``, ``STARTING`` or ``HOLD: <reason>`` for a servo sample's mode and hold reason."""
    try:
        m = Mode(mode).name
    except ValueError:
        m = f"mode {mode}"
    if mode != Mode.HOLD:
        return m
    try:
        r = HoldReason(reason).name.lower()
    except ValueError:
        r = f"reason {reason}"
    return f"{m}: {r}"


@dataclass(frozen=True)
class RecorderSettings:
    """How the recorder samples and scales what it logs.

    Attributes:
        servo_period_ns: the base tick [ns].
        realtime: real-time clock (samples carry CLOCK_MONOTONIC times) or lockstep (simulated time).
        every_3d_ticks: decimation of the arm, tool frame and wrench arrows [ticks].
        path_every_ticks: decimation of the tool paths [ticks].
        force_scale_m_per_n: arrow length per newton [m/N].
        moment_scale_m_per_nm: arrow length per newton metre [m/(N m)].
        avoidance_scale_m_per_n: arrow length of the avoidance force [m/N].
        event_interval_ticks: at most one sensor-rejection or saturation event per joint per this many
            ticks (so a noisy sensor cannot flood the log).
    """

    servo_period_ns: int
    realtime: bool = True
    every_3d_ticks: int = 40
    path_every_ticks: int = 10
    force_scale_m_per_n: float = 0.004
    moment_scale_m_per_nm: float = 0.02
    avoidance_scale_m_per_n: float = 0.01
    event_interval_ticks: int = 500

    def __post_init__(self) -> None:
        if self.servo_period_ns <= 0 or self.every_3d_ticks < 1 or self.path_every_ticks < 1:
            raise ValueError("servo_period_ns, every_3d_ticks and path_every_ticks must be positive")


@dataclass
class _Events:
    ticks: list[int] = field(default_factory=list)
    sim_ns: list[int] = field(default_factory=list)
    wall_ns: list[int] = field(default_factory=list)
    text: list[str] = field(default_factory=list)
    level: list[str] = field(default_factory=list)

    def add(self, tick: int, sim_ns: int, wall_ns: int, text: str, level: str) -> None:
        self.ticks.append(tick)
        self.sim_ns.append(sim_ns)
        self.wall_ns.append(wall_ns)
        self.text.append(text)
        self.level.append(level)

    def clear(self) -> None:
        for lst in (self.ticks, self.sim_ns, self.wall_ns, self.text, self.level):
            lst.clear()


class Recorder:
    """Logs blocks of ring samples and record snapshots of one run into a Rerun recording stream.

    Args:
        rec: the recording stream (see :func:`~nasrem.viewer.rerun_mode.open_recording_stream`).
        robot: the world model's robot (its forward kinematics draws the arm).
        cz: the run's C_z (replaced by :meth:`log_cz` when ``td.params`` says otherwise).
        joint_space: the trajectory is planned in joint space (the desired tool path is then FK(θ_d)).
        obstacles: the run has obstacles (avoidance torques and distance are shown).
        node_names: the node processes, in start order (one series each in the runtime plots).
        settings: sampling and scales.

    Call :meth:`log_static` once, then the ``log_*`` methods as data arrives (``hist.hw`` before
    ``hist.sp`` before ``hist.servo`` for the same ticks, so the joins by tick find their rows), and
    :meth:`flush_events` after each round.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        robot: Robot,
        cz: CoordinateSystem,
        joint_space: bool,
        obstacles: bool,
        node_names: Sequence[str],
        settings: RecorderSettings,
        environment: Sequence[EnvironmentObject] = (),
        force_direction: np.ndarray | None = None,
    ) -> None:
        self.rec = rec
        self.environment = list(environment)
        #: hybrid_force's force direction in C_z axes (None: not a force-controlled run).
        self.force_direction = None if force_direction is None else np.asarray(force_direction, dtype=float)
        self.robot = robot
        self.dof = n = robot.dof
        self.joint_space = joint_space
        self.obstacles = obstacles
        self.node_names = list(node_names)
        self.s = settings
        self.period_ns = settings.servo_period_ns
        self.limits = np.asarray(robot.torque_limits, dtype=float).copy()
        self.kin = CzKinematics(robot, cz)
        self.T_world_ref = _inverse(self.kin.T_ref_world)
        self._zero = np.zeros(n)
        self.cartesian = cz.kind != "joint"
        #: The robot's own meshes (a URDF or MJCF robot's plant), and the links that carry any.
        self.meshes = link_meshes(robot)
        self._mesh_links = sorted({m.link for m in self.meshes if m.link >= 0})
        # Clock: monotonic -> Unix time, measured once.
        self.mono_to_wall_ns = time.time_ns() - time.monotonic_ns()
        self._last_read_wall_ns = time.time_ns()
        # Joins by tick: wall time of each hw sample, SP's wrist wrench of each tick.
        self._wall_tick = np.full(_TABLE, -1, dtype=np.int64)
        self._wall = np.zeros(_TABLE, dtype=np.int64)
        self._wrench_tick = np.full(_TABLE, -1, dtype=np.int64)
        self._wrench = np.zeros((_TABLE, 6))
        self._qd_raw = np.full((_TABLE, n), np.nan)  # the arm's raw velocity readings, joined into SP's rows
        self._last_hw_tick = -1
        self._last_hw_wall = self._last_read_wall_ns
        self._last_wrench = np.zeros(6)
        # Decimation and transition state carried across blocks.
        self._bucket_3d = -1
        self._bucket_path = -1
        self._last_mode_code = -1
        every = self.s.event_interval_ticks
        self._sp_rejected = [
            _FallingEdgeEvents(f"SP rejected the joint {i + 1} reading (comparator)", every) for i in range(n)
        ]
        self._wrist_invalid = _FallingEdgeEvents("SP: wrist sensor reading invalid", every)
        self._saturated = _FallingEdgeEvents("actuator torque saturated (plant clipped the command)", every)
        self._braking = _FallingEdgeEvents("arm braking: no fresh command (the drives' watchdog)", 1)
        # Records.
        self._stats_prev: dict[str, np.ndarray] = {}
        self._node_state: dict[str, int] = {}
        self._node_restarts: dict[str, int] = {}
        self._active = -1
        self._healthy = -1
        self._cz_key: bytes | None = None
        self.events = _Events()
        #: Newest servo tick logged (-1 before the first); the time of record snapshots.
        self.last_tick = -1
        #: Rows logged per ring (``hist.servo`` rows = servo cycles on ``joints/j*/position``).
        self.rows = {"hist.hw": 0, "hist.sp": 0, "hist.servo": 0}
        #: Samples the viewer's ring readers reported lost.
        self.lost = {"hist.hw": 0, "hist.sp": 0, "hist.servo": 0}

    # -- time --------------------------------------------------------------------------------------
    def _now_wall(self) -> int:
        return time.time_ns()

    def _sim_of(self, ticks: np.ndarray) -> np.ndarray:
        return ticks.astype(np.int64) * self.period_ns

    def _wall_of(self, ticks: np.ndarray) -> np.ndarray:
        """Wall time of each tick from the hw join table; extrapolated by the period where missing."""
        t = ticks.astype(np.int64)
        slot = t % _TABLE
        have = self._wall_tick[slot] == t
        out = self._last_hw_wall + (t - self._last_hw_tick) * self.period_ns
        out[have] = self._wall[slot[have]]
        return out

    def _tick_time(self, tick: int) -> tuple[int, int]:
        """(sim_ns, wall_ns) of one tick (for events and record snapshots)."""
        tk = np.array([tick], dtype=np.int64)
        return tick * self.period_ns, int(self._wall_of(tk)[0])

    def _event(self, tick: int, text: str, level: str = _LEVEL_INFO) -> None:
        sim, wall = self._tick_time(tick)
        self.events.add(tick, sim, wall, text, level)

    # -- static ------------------------------------------------------------------------------------
    def _series(self, path: str, names: list[str], colors: list[list[int]], widths: list[float] | None = None) -> None:
        # Min/max aggregation when zoomed out: peaks (errors, torque, ages) stay visible, not averaged away.
        lines = rr.SeriesLines(names=names, colors=colors, widths=widths, aggregation_policy="minmax")
        self.rec.log(path, lines, static=True)

    def log_static(self) -> None:
        """Series names and colours, the world and base frames, the scene's fixed styling."""
        rec = self.rec
        rec.log(bp.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(f"{bp.WORLD}/origin", rr.TransformAxes3D(0.25), static=True)
        T_wb = self.robot.T_world_base
        rec.log(bp.BASE, rr.Transform3D(translation=T_wb[:3, 3], mat3x3=T_wb[:3, :3]), static=True)
        rec.log(bp.BASE, rr.TransformAxes3D(0.18), static=True)
        rec.log(bp.TOOL, rr.TransformAxes3D(0.1), static=True)
        rec.log(bp.CZ_FRAME, rr.TransformAxes3D(0.15), static=True)
        self._log_cz_transform()
        rec.log(bp.ARM_LINKS, rr.LineStrips3D.from_fields(colors=C_ARM, radii=0.012), static=True)
        for k, m in enumerate(self.meshes):  # the robot's own meshes, each in its link's frame
            path = f"{bp.ARM_MESHES}/link{m.link + 1}/mesh{k}" if m.link >= 0 else f"{bp.ARM_MESHES}/fixed/mesh{k}"
            rec.log(path, rr.Mesh3D(vertex_positions=m.vertices, triangle_indices=m.triangles, albedo_factor=C_MESH),
                    static=True)  # fmt: skip
        rec.log(bp.ARM_JOINTS, rr.Points3D.from_fields(colors=[90, 90, 110], radii=0.022), static=True)
        rec.log(bp.ARM_DESIRED, rr.LineStrips3D.from_fields(colors=C_ARM_DESIRED, radii=0.006), static=True)
        rec.log(bp.PATH_ACTUAL, rr.Points3D.from_fields(colors=C_MEASURED, radii=0.004), static=True)
        rec.log(bp.PATH_DESIRED, rr.Points3D.from_fields(colors=C_DESIRED, radii=0.003), static=True)
        rec.log(bp.WRENCH_FORCE, rr.Arrows3D.from_fields(colors=C_FORCE, radii=0.006), static=True)
        rec.log(bp.WRENCH_MOMENT, rr.Arrows3D.from_fields(colors=C_MOMENT, radii=0.006), static=True)
        rec.log(bp.AVOIDANCE_FORCE, rr.Arrows3D.from_fields(colors=[255, 200, 0], radii=0.008), static=True)
        self._log_environment()
        torque_names = ["τ commanded", "τ demand"] + (["τ_avd"] if self.obstacles else []) + ["+limit", "−limit"]
        torque_colors = [C_MEASURED, C_DEMAND] + ([C_AVOID] if self.obstacles else []) + [C_LIMIT, C_LIMIT]
        for i in range(self.dof):
            j, s = bp.joint(i), bp.sensor(i)
            self._series(f"{j}/position", ["θ_d desired", "θ measured"], [C_DESIRED, C_MEASURED])
            self._series(f"{j}/velocity", ["θ̇_d desired", "θ̇ measured"], [C_DESIRED, C_MEASURED])
            self._series(f"{j}/error", ["θ_d − θ"], [C_LIMIT])
            self._series(f"{j}/torque", torque_names, torque_colors)
            self._series(f"{s}/position", ["θ raw (encoder)", "θ filtered (SP)"], [C_RAW, C_FILTERED])
            self._series(f"{s}/velocity", ["θ̇ raw (sensor)", "θ̇ filtered (SP)"], [C_RAW, C_FILTERED])
            self._series(f"{s}/torque", ["τ measured", "τ applied"], [C_RAW, C_TRUE])
        self._series(bp.WRIST_FORCE, ["f_x", "f_y", "f_z"], C_XYZ)
        self._series(bp.WRIST_MOMENT, ["m_x", "m_y", "m_z"], C_XYZ)
        self._series(bp.CART_ERR_POS, ["e_x", "e_y", "e_z"], C_XYZ)
        self._series(bp.CART_ERR_ROT, ["e_rx", "e_ry", "e_rz"], C_XYZ)
        self._series(bp.WM_AGE, ["dynamics terms", "kinematics terms"], [C_DEMAND, C_MEASURED])
        self._series(bp.WM_MANIP, ["manipulability"], [C_TRUE])
        self._series(bp.WM_DAMPING, ["λ"], [C_DEMAND])
        self._series(bp.WM_AVD_DIST, ["nearest obstacle"], [C_AVOID])
        self._series(bp.RT_LATENCY, ["sensor → torque"], [C_MEASURED])
        palette = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
                   [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]]  # fmt: skip
        colors = [palette[k % len(palette)] for k in range(len(self.node_names))]
        # The viewer's own series start hidden (its slow period dwarfs the chain's numbers); click the legend.
        shown = [name != "viewer" for name in self.node_names]
        for path in (bp.RT_LATENESS, bp.RT_COMPUTE, bp.RT_MISSES):
            self.rec.log(path, rr.SeriesLines(names=self.node_names, colors=colors, visible_series=shown), static=True)

    def _log_environment(self) -> None:
        """The plant's objects (plant.environment), in the world frame; and the force plots' series."""
        for obj in self.environment:
            w, x, y, z = matrix_to_quat(obj.T_world[:3, :3])
            q = [x, y, z, w]
            path = f"{bp.ENVIRONMENT}/{obj.name}"
            shape: rr.Boxes3D | rr.Ellipsoids3D
            if obj.shape == "box":
                shape = rr.Boxes3D(
                    half_sizes=[obj.mujoco_size],
                    centers=[obj.T_world[:3, 3]],
                    quaternions=[rr.Quaternion(xyzw=q)],
                    colors=C_ENVIRONMENT,
                    fill_mode="solid",
                )
            else:
                shape = rr.Ellipsoids3D(
                    half_sizes=[[obj.size[0]] * 3],
                    centers=[obj.T_world[:3, 3]],
                    colors=C_ENVIRONMENT,
                    fill_mode="solid",
                )
            self.rec.log(path, shape, static=True)  # fmt: skip
        if self.force_direction is not None:
            self._series(bp.FORCE_ALONG, ["f_d set point", "f measured (wrist → WM)"], [C_DESIRED, C_MEASURED])
            self._series(bp.FORCE_TRUE, ["f true (MuJoCo contact)"], [C_TRUE])
            self._series(bp.FORCE_PHASE, ["phase"], [C_DEMAND])

    def log_recorded(self, rec: Recording) -> None:
        """A replay's recording beside it (``nasrem replay --rerun``): the recorded θ, θ̇, θ_d − θ and τ of
        every joint as series of their own under each joint's position, velocity, error and torque
        plots, on the servo_cycle and sim_time timelines, so recorded and replayed show on one timeline."""
        have = rec.present["servo"]
        b = rec.streams["servo"][have]
        if not len(b):
            return
        ticks = b["src_tick"].astype(np.int64)
        sim = rec.streams["hw"]["sim_time_ns"][have]
        times = [
            rr.TimeColumn("servo_cycle", sequence=ticks),
            rr.TimeColumn("sim_time", duration=sim.astype(np.int64).astype("timedelta64[ns]")),
        ]
        series = {
            "position": ("θ recorded", b["q"]),
            "velocity": ("θ̇ recorded", b["qd"]),
            "error": ("θ_d − θ recorded", b["q_d"] - b["q"]),
            "torque": ("τ recorded", b["tau"]),
        }
        for i in range(self.dof):
            j = bp.joint(i)
            for plot, (name, values) in series.items():
                self._series(f"{j}/{plot}/recorded", [name], [C_RAW])
                self.rec.send_columns(f"{j}/{plot}/recorded", times, _scalars(values[:, i]))

    # -- C_z ---------------------------------------------------------------------------------------
    def _log_cz_transform(self) -> None:
        T = self.T_world_ref
        self.rec.log(bp.CZ_FRAME, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)

    def log_cz(self, params: np.ndarray) -> None:
        """A ``td.params`` snapshot: if C_z changed (kind, T_w, T_ee), use it for the tool and frames."""
        key = bytes(np.ascontiguousarray(params).tobytes())
        if key == self._cz_key:
            return
        self._cz_key = key
        kind = CZ_NAMES.get(int(params["cz_kind"]))
        if kind is None:
            return
        cz = CoordinateSystem(kind, np.array(params["T_w"], dtype=float), np.array(params["T_ee"], dtype=float))
        self.kin.set_coordinates(cz)
        self.T_world_ref = _inverse(self.kin.T_ref_world)
        self.cartesian = kind != "joint"
        self._log_cz_transform()

    # -- rings -------------------------------------------------------------------------------------
    def log_hw(self, b: np.ndarray, lost: int = 0) -> None:
        """A block of ``hist.hw`` samples: torque readings, latency, saturation (raw θ̇ is joined into SP's rows)."""
        self._lost("hist.hw", lost, b)
        n = len(b)
        if n == 0:
            return
        ticks = b["tick"].astype(np.int64)
        now = self._now_wall()
        if self.s.realtime:
            wall = b["t_sample_ns"].astype(np.int64) + self.mono_to_wall_ns
        else:
            step = (now - self._last_read_wall_ns) / n
            wall = self._last_read_wall_ns + np.rint(step * np.arange(1, n + 1)).astype(np.int64)
        self._last_read_wall_ns = now
        slot = ticks % _TABLE
        self._wall_tick[slot] = ticks
        self._wall[slot] = wall
        self._last_hw_tick = int(ticks[-1])
        self._last_hw_wall = int(wall[-1])
        times = _times(ticks, b["sim_time_ns"], wall)
        send = self.rec.send_columns
        self._qd_raw[slot] = b["qd_meas"]
        self._send_pairs("torque", bp.sensor, times, b["tau_meas"], b["tau_applied"])
        lat = b["latency_ns"]
        has = lat >= 0
        if has.any():
            send(bp.RT_LATENCY, _times(ticks[has], b["sim_time_ns"][has], wall[has]), _scalars(lat[has] / 1e3))
        if self.force_direction is not None:  # MuJoCo's contact force, world → C_z axes, along n
            f_cz = b["contact_force"] @ self.kin.R_ref_world.T
            send(bp.FORCE_TRUE, times, _scalars(f_cz @ self.force_direction))
        self._saturated.feed(~b["saturated"].astype(bool), ticks, self._event)
        self._braking.feed(b["drive_state"] != DRIVE_BRAKING, ticks, self._event)
        self.rows["hist.hw"] += n

    def log_sp(self, b: np.ndarray, lost: int = 0) -> None:
        """A block of ``hist.sp`` samples: raw vs filtered θ, filtered θ̇, the wrist wrench, validity."""
        block = self._joined_block("hist.sp", b, lost)
        if block is None:
            return
        ticks, times = block
        n = len(b)
        send = self.rec.send_columns
        slot = ticks % _TABLE
        qd_raw = self._qd_raw[slot]
        qd_raw[self._wall_tick[slot] != ticks] = np.nan  # no hw sample of that tick seen (yet)
        self._send_pairs("position", bp.sensor, times, b["q_raw"], b["q"])
        self._send_pairs("velocity", bp.sensor, times, qd_raw, b["qd"])
        w = b["wrench"]
        send(bp.WRIST_FORCE, times, _scalars(w[:, :3]))
        send(bp.WRIST_MOMENT, times, _scalars(w[:, 3:]))
        self._wrench_tick[slot] = ticks
        self._wrench[slot] = w
        self._last_wrench[:] = w[-1]
        # Validity transitions (comparator rejections), at most one event per joint per interval.
        valid = b["valid"].astype(bool)
        for i, events in enumerate(self._sp_rejected):
            events.feed(valid[:, i], ticks, self._event)
        self._wrist_invalid.feed(b["wrist_valid"].astype(bool), ticks, self._event)
        self.rows["hist.sp"] += n

    def log_servo(self, b: np.ndarray, lost: int = 0) -> None:
        """A block of ``hist.servo`` samples: every servo cycle's set point, state, torque, mode, WM terms."""
        block = self._joined_block("hist.servo", b, lost)
        if block is None:
            return
        ticks, times = block
        n = len(b)
        send = self.rec.send_columns
        q_d, q = b["q_d"], b["q"]
        tau, demand, avd = b["tau"], b["tau_demand"], b["tau_avd"]
        self._send_pairs("position", bp.joint, times, q_d, q)
        self._send_pairs("velocity", bp.joint, times, b["qd_d"], b["qd"])
        k_t = 5 if self.obstacles else 4
        torque = np.empty((n, k_t))
        for i in range(self.dof):
            j = bp.joint(i)
            send(f"{j}/error", times, _scalars(q_d[:, i] - q[:, i]))
            torque[:, 0] = tau[:, i]
            torque[:, 1] = demand[:, i]
            if self.obstacles:
                torque[:, 2] = avd[:, i]
            torque[:, -2] = self.limits[i]
            torque[:, -1] = -self.limits[i]
            send(f"{j}/torque", times, _scalars(torque))
        if self.cartesian:
            e = b["e_x"]
            send(bp.CART_ERR_POS, times, _scalars(e[:, :3]))
            send(bp.CART_ERR_ROT, times, _scalars(e[:, 3:]))
        period_ms = self.period_ns / 1e6
        age = np.empty((n, 2))
        age[:, 0] = b["dynamics_age_ticks"] * period_ms
        age[:, 1] = b["kinematics_age_ticks"] * period_ms
        age[b["dynamics_age_ticks"] < 0, 0] = np.nan
        age[b["kinematics_age_ticks"] < 0, 1] = np.nan
        send(bp.WM_AGE, times, _scalars(age))
        send(bp.WM_MANIP, times, _scalars(b["manipulability"]))
        send(bp.WM_DAMPING, times, _scalars(b["damping"]))
        if self.force_direction is not None:
            along = np.empty((n, 2))
            along[:, 0] = b["f_d"][:, :3] @ self.force_direction
            along[:, 1] = b["wrench"][:, :3] @ self.force_direction  # (NaN while the wrench is not valid)
            send(bp.FORCE_ALONG, times, _scalars(along))
            send(bp.FORCE_PHASE, times, _scalars(b["force_phase"].astype(float)))
        self._log_modes(b, ticks)
        self._log_scene(b, ticks)
        self.last_tick = int(ticks[-1])
        self.rows["hist.servo"] += n

    def _joined_block(self, ring: str, b: np.ndarray, lost: int) -> tuple[np.ndarray, Any] | None:
        """Count losses of ``ring``; the block's ticks and its times on the three timelines (None: empty).

        SP and servo samples carry no time of their own: they take the simulated and wall time of the
        arm's sample of the same tick (``hist.hw`` is drained first).
        """
        self._lost(ring, lost, b)
        if len(b) == 0:
            return None
        ticks = b["tick"].astype(np.int64)
        return ticks, _times(ticks, self._sim_of(ticks), self._wall_of(ticks))

    def _send_pairs(
        self, series: str, entity: Callable[[int], str], times: Any, first: np.ndarray, second: np.ndarray
    ) -> None:
        """Per joint i, the two columns ``first[:, i]``, ``second[:, i]`` as one two-line plot ``entity(i)/series``."""
        two = np.empty((len(first), 2))
        for i in range(self.dof):
            two[:, 0] = first[:, i]
            two[:, 1] = second[:, i]
            self.rec.send_columns(f"{entity(i)}/{series}", times, _scalars(two))

    def _log_modes(self, b: np.ndarray, ticks: np.ndarray) -> None:
        code = b["mode"].astype(np.int64) * 256 + b["hold_reason"].astype(np.int64)
        prev = np.empty_like(code)
        prev[0] = self._last_mode_code
        prev[1:] = code[:-1]
        idx = np.flatnonzero(code != prev)
        if idx.size == 0:
            return
        states = []
        for k in idx:
            m, r, t = int(b["mode"][k]), int(b["hold_reason"][k]), int(ticks[k])
            states.append(mode_text(m, r))
            last_mode = self._last_mode_code // 256 if self._last_mode_code >= 0 else -1
            if m == Mode.HOLD:
                self._event(t, f"servo {mode_text(m, r).replace(': ', ' (', 1)})", _LEVEL_WARN)
            elif last_mode == Mode.HOLD:
                self._event(t, f"servo resumed: {mode_text(m, r)}", _LEVEL_INFO)
            self._last_mode_code = m * 256 + r
        sel = ticks[idx]
        self.rec.send_columns(
            bp.SERVO_MODE, _times(sel, self._sim_of(sel), self._wall_of(sel)), rr.StateChange.columns(state=states)
        )

    def _tool_world(self, q: np.ndarray) -> np.ndarray:
        """4x4 world pose of the C_z tool frame at joint positions ``q`` (world model FK)."""
        self.kin.update(q, self._zero)
        return self.T_world_ref @ self.kin.T

    def _log_scene(self, b: np.ndarray, ticks: np.ndarray) -> None:
        send = self.rec.send_columns
        # Tool paths: actual from the kinematics' x in C_z, desired from x_d (Cartesian) or FK(θ_d).
        idx, self._bucket_path = _decimate(ticks, self.s.path_every_ticks, self._bucket_path)
        if idx.size:
            sel = ticks[idx]
            times = _times(sel, self._sim_of(sel), self._wall_of(sel))
            R, p = self.T_world_ref[:3, :3], self.T_world_ref[:3, 3]
            x = b["x"][idx] @ R.T + p
            send(bp.PATH_ACTUAL, times, _points(x))
            if self.joint_space:
                x_d = np.array([self._tool_world(qq)[:3, 3] for qq in b["q_d"][idx]])
            else:
                x_d = b["x_d"][idx] @ R.T + p
            send(bp.PATH_DESIRED, times, _points(x_d))
        # Arm, tool frame, wrench arrows.
        idx, self._bucket_3d = _decimate(ticks, self.s.every_3d_ticks, self._bucket_3d)
        if idx.size == 0:
            return
        sel = ticks[idx]
        times = _times(sel, self._sim_of(sel), self._wall_of(sel))
        m = len(idx)
        n_pts = self.dof + 3
        strips = np.empty((m, n_pts, 3))
        tool_T = np.empty((m, 4, 4))
        base = self.robot.T_world_base[:3, 3]
        link_T = np.empty((m, self.dof, 4, 4))
        for r, k in enumerate(idx):
            poses = self.robot.frame_poses(b["q"][k])
            strips[r, 0] = base
            for i in range(self.dof):
                link_T[r, i] = poses[f"link{i + 1}"]
                strips[r, i + 1] = link_T[r, i, :3, 3]
            strips[r, self.dof + 1] = poses["flange"][:3, 3]
            tool_T[r] = self._tool_world(b["q"][k])
            strips[r, self.dof + 2] = tool_T[r, :3, 3]
        send(bp.ARM_LINKS, times, _strips(strips))
        for i in self._mesh_links:
            send(f"{bp.ARM_MESHES}/link{i + 1}", times, _poses(link_T[:, i]))
        send(bp.ARM_JOINTS, times, _points(strips[:, 1:].reshape(-1, 3), per_row=n_pts - 1))
        send(bp.TOOL, times, _poses(tool_T))
        if self.joint_space:
            ghost = np.empty((m, n_pts, 3))
            for r, k in enumerate(idx):
                poses = self.robot.frame_poses(b["q_d"][k])
                ghost[r, 0] = base
                for i in range(self.dof):
                    ghost[r, i + 1] = poses[f"link{i + 1}"][:3, 3]
                ghost[r, self.dof + 1] = poses["flange"][:3, 3]
                ghost[r, self.dof + 2] = self._tool_world(b["q_d"][k])[:3, 3]
            send(bp.ARM_DESIRED, times, _strips(ghost))
        # Wrist wrench (SP's, tool frame) as arrows at the tool point, in world axes.
        w = np.empty((m, 6))
        slot = sel % _TABLE
        have = self._wrench_tick[slot] == sel
        w[:] = self._last_wrench
        w[have] = self._wrench[slot[have]]
        Rt = tool_T[:, :3, :3]
        f = np.einsum("mij,mj->mi", Rt, w[:, :3]) * self.s.force_scale_m_per_n
        mo = np.einsum("mij,mj->mi", Rt, w[:, 3:]) * self.s.moment_scale_m_per_nm
        origins = tool_T[:, :3, 3]
        send(bp.WRENCH_FORCE, times, _arrows(origins, f))
        send(bp.WRENCH_MOMENT, times, _arrows(origins, mo))

    def _lost(self, ring: str, lost: int, b: np.ndarray) -> None:
        if lost <= 0:
            return
        self.lost[ring] += lost
        tick = int(b["tick"][0]) if len(b) else max(self.last_tick, 0)
        self._event(tick, f"viewer lost {lost} samples of {ring} (it fell behind the ring)", _LEVEL_ERROR)

    # -- records -----------------------------------------------------------------------------------
    def log_node_stats(self, stats: dict[str, np.ndarray], tick: int | None = None) -> None:
        """Snapshots of every ``stats.<node>``: lateness and compute p99 since the last call, misses.

        Also logs node failures (with the node's error text) and restarts as events.
        """
        tick = self.last_tick if tick is None else tick
        if tick < 0:
            tick = 0
        k = len(self.node_names)
        late = np.full(k, np.nan)
        comp = np.full(k, np.nan)
        miss = np.full(k, np.nan)
        any_new = False
        for j, name in enumerate(self.node_names):
            v = stats.get(name)
            if v is None:
                continue
            state = int(v["state"])
            old_state = self._node_state.get(name)
            if state != old_state:
                self._node_state[name] = state
                if state == NodeState.FAILED:
                    err = bytes(v["error"].item()).rstrip(b"\0").decode("utf-8", "replace")
                    self._event(tick, f"node {name} FAILED: {err}", _LEVEL_ERROR)
            restarts = int(v["restarts"])
            if restarts > self._node_restarts.get(name, 0):
                self._event(tick, f"node {name} restarted (restart {restarts})", _LEVEL_WARN)
            self._node_restarts[name] = max(restarts, self._node_restarts.get(name, 0))
            prev = self._stats_prev.get(name)
            miss[j] = float(v["misses"])
            if prev is not None and int(v["cycles"]) > int(prev["cycles"]):
                d_late = v["lateness_hist"].astype(np.int64) - prev["lateness_hist"]
                d_comp = v["compute_hist"].astype(np.int64) - prev["compute_hist"]
                if (d_late >= 0).all() and (d_comp >= 0).all():
                    late[j] = percentiles_from_histogram(d_late, (99.0,), float(v["lateness_max_ns"]))[99.0] / 1e3
                    comp[j] = percentiles_from_histogram(d_comp, (99.0,), float(v["compute_max_ns"]))[99.0] / 1e3
                    any_new = True
            self._stats_prev[name] = v.copy()
        if not any_new and np.isnan(miss).all():
            return
        tk = np.array([tick], dtype=np.int64)
        times = _times(tk, self._sim_of(tk), np.array([self._now_wall()], dtype=np.int64))
        send = self.rec.send_columns
        if any_new:
            send(bp.RT_LATENESS, times, _scalars(late[None, :]))
            send(bp.RT_COMPUTE, times, _scalars(comp[None, :]))
        send(bp.RT_MISSES, times, _scalars(miss[None, :]))

    def log_restarts(self, restarts: np.ndarray, tick: int | None = None) -> None:
        """The supervisor record's per-node restart counts (start order): a new restart is an event."""
        tick = max(self.last_tick if tick is None else tick, 0)
        for j, name in enumerate(self.node_names[: len(restarts)]):
            r = int(restarts[j])
            if r > self._node_restarts.get(name, 0):
                self._event(tick, f"supervisor restarts node {name} (restart {r})", _LEVEL_WARN)
                self._node_restarts[name] = r

    def log_activation(self, act: np.ndarray, tick: int | None = None) -> None:
        """A ``wm.activation`` snapshot: which support computations are active and fresh (§4, fig. 5)."""
        tick = max(self.last_tick if tick is None else tick, 0)
        active, healthy = int(act["active"]), int(act["healthy"])
        if active == self._active and healthy == self._healthy:
            return
        tk = np.array([tick], dtype=np.int64)
        times = _times(tk, self._sim_of(tk), self._wall_of(tk))
        changed = []
        for bit, name in SUPPORT_NAMES.items():
            was = (self._active & bit, self._healthy & bit) if self._active >= 0 else None
            now = (active & bit, healthy & bit)
            if was == now:
                continue
            state = "off" if not now[0] else ("active" if now[1] else "active, stale")
            self.rec.send_columns(bp.support_path(name), times, rr.StateChange.columns(state=[state]))
            changed.append(f"{name}: {state}")
        self._active, self._healthy = active, healthy
        on = [name for bit, name in SUPPORT_NAMES.items() if active & bit]
        self._event(
            tick, "WM support computations: " + (", ".join(changed) or "-") + f" (active: {', '.join(on) or 'none'})"
        )

    def log_obstacles(self, obs: np.ndarray, tick: int | None = None) -> None:
        """An ``l2.obstacles`` snapshot: spheres, and their distance of influence as faint shells."""
        tick = max(self.last_tick if tick is None else tick, 0)
        count = max(0, min(int(obs["count"]), len(obs["radius"])))
        if count == 0:
            return
        tk = np.array([tick], dtype=np.int64)
        times = _times(tk, self._sim_of(tk), self._wall_of(tk))
        c = np.array(obs["center"][:count], dtype=float).reshape(-1, 3)
        r = np.array(obs["radius"][:count], dtype=float)
        rho = np.array(obs["rho0"][:count], dtype=float)
        half = np.repeat(r[:, None], 3, axis=1)
        shell = np.repeat((r + rho)[:, None], 3, axis=1)
        cols = rr.Ellipsoids3D.columns(
            centers=c, half_sizes=half, colors=[C_OBSTACLE] * count, fill_mode=["solid"] * count
        )
        self.rec.send_columns(bp.OBSTACLES, times, cols.partition([count]))
        cols = rr.Ellipsoids3D.columns(
            centers=c, half_sizes=shell, colors=[C_INFLUENCE] * count, fill_mode=["majorwireframe"] * count
        )
        self.rec.send_columns(bp.INFLUENCE, times, cols.partition([count]))
        self._event(tick, f"L2 obstacles: {count} sphere(s), radii {', '.join(f'{x:.3g}' for x in r)} m")

    def log_avoidance(self, avd: np.ndarray, tick: int | None = None) -> None:
        """A ``wm.avoidance`` snapshot: the avoidance force at the closest point, the distance."""
        src = int(avd["src_tick"])
        tick = src if src >= 0 else max(self.last_tick if tick is None else tick, 0)
        tk = np.array([tick], dtype=np.int64)
        times = _times(tk, self._sim_of(tk), self._wall_of(tk))
        p = np.array(avd["closest_point"], dtype=float).reshape(1, 3)
        v = np.array(avd["force"], dtype=float).reshape(1, 3) * self.s.avoidance_scale_m_per_n
        self.rec.send_columns(bp.AVOIDANCE_FORCE, times, _arrows(p, v))
        self.rec.send_columns(bp.WM_AVD_DIST, times, _scalars(np.array([float(avd["min_distance_m"])])))

    def log_request(self, req: np.ndarray, tick: int | None = None) -> None:
        """A ``cmd.request`` snapshot: a parameter change asked for at run time (``nasrem set``)."""
        tick = max(self.last_tick if tick is None else tick, 0)
        key = bytes(req["key"].item()).rstrip(b"\0").decode("utf-8", "replace")
        value = bytes(req["value"].item()).rstrip(b"\0").decode("utf-8", "replace")
        self._event(tick, f"request {int(req['request_id'])}: set {key} = {value}")

    def log_ack(self, who: str, ack: np.ndarray, tick: int | None = None) -> None:
        """A ``<who>.ack`` snapshot: the status returned for a request (§2: every request gets one)."""
        t = int(ack["tick"])
        tick = t if t >= 0 else max(self.last_tick if tick is None else tick, 0)
        code = int(ack["status"])
        message = bytes(ack["message"].item()).rstrip(b"\0").decode("utf-8", "replace")
        level = _LEVEL_INFO if code == Status.OK else _LEVEL_WARN
        text = f"{who} answers request {int(ack['request_id'])}: {Status.name_of(code)}"
        self._event(tick, text + (f" ({message})" if message else ""), level)

    def log_text(self, tick: int, text: str, level: str = _LEVEL_INFO) -> None:
        """Queue a free text event (e.g. the run's start and end) for :meth:`flush_events`."""
        self._event(max(tick, 0), text, level)

    def flush_events(self) -> None:
        """Send the queued events as one ``TextLog`` column batch."""
        ev = self.events
        if not ev.ticks:
            return
        order = np.argsort(np.array(ev.ticks), kind="stable")
        ticks = np.array(ev.ticks, dtype=np.int64)[order]
        times = _times(ticks, np.array(ev.sim_ns, dtype=np.int64)[order], np.array(ev.wall_ns, dtype=np.int64)[order])
        text = [ev.text[i] for i in order]
        level = [ev.level[i] for i in order]
        self.rec.send_columns(bp.EVENTS, times, rr.TextLog.columns(text=text, level=level))
        ev.clear()
