"""The default layout of the nasrem view (a Rerun blueprint) and the entity paths it shows.

::

    ┌──────────────────────────┬────────────────────────────────────────────────────┐
    │ 3D: arm, tool paths,     │ tabs: joint position | velocity | tracking error |  │
    │ wrench, obstacles, C_z   │       torque | sensors | (Cartesian error)          │
    │ frames                   │  one plot per joint                                 │
    ├──────────────────────────┼─────────────────────────┬──────────────────────────┤
    │ state: servo mode, WM    │ WM service: age, w, λ,  │ runtime: lateness,        │
    │ support computations     │ avoidance distance      │ compute, misses, latency  │
    ├──────────────────────────┤                         │                           │
    │ events (TextLog)         │                         │                           │
    └──────────────────────────┴─────────────────────────┴──────────────────────────┘

The time panel starts on the ``servo_cycle`` timeline; ``sim_time`` and ``wall_time`` are one click
away. The tool paths show their whole history up to the time cursor, everything else its latest value.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

#: The three timelines every sample is logged on.
TIMELINES = ("servo_cycle", "sim_time", "wall_time")

# Entity paths (also used by the recorder, so the two cannot drift apart).
WORLD = "world"
ARM_LINKS = "world/arm/links"
ARM_MESHES = "world/arm/meshes"  # the robot's own meshes (URDF/MJCF robots), one entity per link
ARM_JOINTS = "world/arm/joints"
ARM_DESIRED = "world/arm/desired"
TOOL = "world/arm/tool"
BASE = "world/base"
CZ_FRAME = "world/cz"
PATH_ACTUAL = "world/tool_path/actual"
PATH_DESIRED = "world/tool_path/desired"
WRENCH_FORCE = "world/wrench/force"
WRENCH_MOMENT = "world/wrench/moment"
OBSTACLES = "world/obstacles"
INFLUENCE = "world/obstacles/influence"
AVOIDANCE_FORCE = "world/avoidance/force"
ENVIRONMENT = "world/environment"  # the plant's objects the tool tip can touch (plant.environment)
FORCE_ALONG = "force/along_direction"  # hybrid_force: set point, the world model's wrench, MuJoCo's contact force
FORCE_TRUE = "force/contact_true"
FORCE_PHASE = "force/phase"
EVENTS = "events"
STATE = "state"
SERVO_MODE = "state/servo_mode"
WRIST_FORCE = "sensors/wrist/force"
WRIST_MOMENT = "sensors/wrist/moment"
CART_ERR_POS = "cartesian/error/position"
CART_ERR_ROT = "cartesian/error/orientation"
WM_AGE = "wm/age_ms"
WM_MANIP = "wm/manipulability"
WM_DAMPING = "wm/damping"
WM_AVD_DIST = "wm/avoidance_distance_m"
RT_LATENESS = "runtime/lateness_p99_us"
RT_COMPUTE = "runtime/compute_p99_us"
RT_MISSES = "runtime/misses"
RT_LATENCY = "runtime/sensor_to_torque_us"


def joint(i: int) -> str:
    """Entity prefix of joint ``i`` (0-based) under ``joints/``: ``joints/j1`` ..."""
    return f"joints/j{i + 1}"


def sensor(i: int) -> str:
    """Entity prefix of joint ``i``'s sensor readings: ``sensors/j1`` ..."""
    return f"sensors/j{i + 1}"


def support_path(name: str) -> str:
    """State-timeline entity of one WM support computation."""
    return f"{STATE}/supports/{name}"


def _history_ranges() -> rrb.VisibleTimeRanges:
    """Everything from the start up to the time cursor, on every timeline."""
    return rrb.VisibleTimeRanges(
        [
            rrb.VisibleTimeRange(t, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
            for t in TIMELINES
        ]
    )


def _plot(name: str, origin: str) -> rrb.TimeSeriesView:
    """A time series view of ``origin`` showing its whole history up to the time cursor."""
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
    return rrb.TimeSeriesView(
        name=name, origin=origin, axis_x=rrb.TimeAxis(view_range=whole), plot_legend=rrb.Corner2D.LeftTop
    )


def _joint_grid(name: str, dof: int, leaf: str, title: str) -> rrb.Grid:
    views = [_plot(f"j{i + 1} {title}", f"/{joint(i)}/{leaf}") for i in range(dof)]
    return rrb.Grid(*views, grid_columns=3 if dof > 4 else 2, name=name)


def _sensor_grid(dof: int) -> rrb.Grid:
    views: list[rrb.TimeSeriesView] = []
    for i in range(dof):
        views.append(_plot(f"j{i + 1} θ raw / filtered [rad]", f"/{sensor(i)}/position"))
        views.append(_plot(f"j{i + 1} θ̇ raw / filtered [rad/s]", f"/{sensor(i)}/velocity"))
    views.append(_plot("wrist force [N] (tool frame)", f"/{WRIST_FORCE}"))
    views.append(_plot("wrist moment [N m] (tool frame)", f"/{WRIST_MOMENT}"))
    return rrb.Grid(*views, grid_columns=4, name="Sensors (SP)")


def default_blueprint(dof: int, cartesian: bool = False, obstacles: bool = False, force: bool = False) -> rrb.Blueprint:
    """The default layout for an arm with ``dof`` joints (see the module docstring).

    Args:
        dof: number of joints (one plot per joint in each joint tab).
        cartesian: add the Cartesian error tab (C_z is Cartesian) and make it the first tab.
        obstacles: show the avoidance distance plot.
        force: a force-controlled run (hybrid_force): the force tab first.
    """
    path_ranges = _history_ranges()
    scene = rrb.Spatial3DView(
        name="Arm, tool paths, wrench, obstacles (world frame)",
        origin=f"/{WORLD}",
        overrides={f"/{PATH_ACTUAL}": path_ranges, f"/{PATH_DESIRED}": path_ranges},
        eye_controls=rrb.EyeControls3D(position=(1.25, -1.25, 1.0), look_target=(0.1, 0.0, 0.4), eye_up=(0, 0, 1)),
    )
    joint_tabs: list[rrb.Container] = [
        _joint_grid("Position", dof, "position", "θ desired / measured [rad]"),
        _joint_grid("Velocity", dof, "velocity", "θ̇ desired / measured [rad/s]"),
        _joint_grid("Tracking error", dof, "error", "θ_d − θ [rad]"),
        _joint_grid("Torque", dof, "torque", "τ vs limit [N m]"),
        _sensor_grid(dof),
    ]
    if cartesian:
        joint_tabs.insert(
            0,
            rrb.Vertical(
                _plot("tool position error in C_z [m]", f"/{CART_ERR_POS}"),
                _plot("tool orientation error in C_z [rad]", f"/{CART_ERR_ROT}"),
                name="Cartesian error",
            ),
        )
    if force:
        joint_tabs.insert(
            0,
            rrb.Vertical(
                rrb.TimeSeriesView(
                    name="force along the task's direction [N]: set point, world model (wrist), MuJoCo contact",
                    origin="/force",
                    contents=[f"/{FORCE_ALONG}", f"/{FORCE_TRUE}"],
                ),
                _plot("force task phase (0 none 1 approach 2 press 3 slide 4 release 5 retract 6 done 7 aborted)",
                      f"/{FORCE_PHASE}"),
                row_shares=[3, 1],
                name="Force",
            ),
        )  # fmt: skip
    wm_views: list[rrb.TimeSeriesView] = [
        _plot("age of the dynamics / kinematics terms [ms]", f"/{WM_AGE}"),
        _plot("manipulability √det(J Jᵀ)", f"/{WM_MANIP}"),
        _plot("λ of the damped inverse", f"/{WM_DAMPING}"),
    ]
    if obstacles:
        wm_views.append(_plot("distance to the nearest obstacle [m]", f"/{WM_AVD_DIST}"))
    runtime_views = [
        _plot("wake-up lateness p99 per node [µs]", f"/{RT_LATENESS}"),
        _plot("compute (cycle) time p99 per node [µs]", f"/{RT_COMPUTE}"),
        _plot("deadline misses per node (total)", f"/{RT_MISSES}"),
        _plot("sensor-to-torque latency [µs]", f"/{RT_LATENCY}"),
    ]
    layout = rrb.Horizontal(
        rrb.Vertical(
            scene,
            rrb.StateTimelineView(name="servo mode and WM support computations", origin=f"/{STATE}"),
            rrb.TextLogView(name="safety and runtime events", origin=f"/{EVENTS}"),
            row_shares=[5, 2, 2],
        ),
        rrb.Vertical(
            rrb.Tabs(*joint_tabs, active_tab=0, name="Joints"),
            rrb.Horizontal(
                rrb.Tabs(*wm_views, name="World model service"),
                rrb.Tabs(*runtime_views, name="Runtime"),
            ),
            row_shares=[3, 2],
        ),
        column_shares=[2, 3],
    )
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="servo_cycle", state="collapsed"),
        auto_views=False,
    )


def node_series_names(node_names: Sequence[str]) -> list[str]:
    """Series names of the per-node runtime plots (one series per node, in start order)."""
    return list(node_names)
