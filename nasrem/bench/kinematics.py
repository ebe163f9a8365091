"""The kinematics support's per-cycle work by the real node against the same math as bare Pinocchio calls."""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

import numpy as np
import pinocchio as pin

from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.runtime.stats import CycleStats, stats_record_name
from nasrem.wm.inverses import singularity_robust_lambda


# -- kinematics support vs bare Pinocchio ----------------------------------------------------------
def bench_kinematics(cfg: dict[str, Any], rounds: int, inner: int, seed: int = 0) -> dict[str, Any]:
    """The kinematics support's cycle (the real node on a real segment) against bare Pinocchio/numpy.

    Each round times ``inner`` node cycles, each on a freshly published SP state (the publish, SP's
    work, is outside the timed region), then ``inner`` bare evaluations of the same math on the same
    states; the figure is the median over rounds of the mean ns per call. Also times the runtime's
    per-cycle bookkeeping (stats update and publish) that every node process adds.

    Two bare references, both computing what the node computes (the tool frame's pose and Jacobian
    from Pinocchio, in ``LOCAL`` axes for an ``end_effector`` C_z, rotated into the C_z reference
    frame only when it is not the robot's world; J Jᵀ, w, J⁺, N): ``bare`` with numpy's array API
    (``det``, ``solve``; the issue's reference, → ``ratio``), and ``bare_lapack`` with LAPACK's Cholesky
    calls (``potrf`` / ``potrs``, and the damped factor near a singularity) into preallocated arrays,
    as the node made them before its kernel: the math as the fewest calls from Python
    (→ ``ratio_vs_bare_lapack``). Like the node's, each of its calls follows SP's publish of the state
    (outside the timed region), so both meet the same caches; ``bare_lapack_back_to_back_us`` is the
    same reference called back to back.
    Beside it, the node's reader reading SP's state and its writer publishing ``wm.kinematics``, each
    alone: ``floor_vs_bare_lapack`` is the ratio of a node whose cycle were that and the math.

    The node makes its inverse in one compiled call (:mod:`nasrem.wm.kernels`), not the LAPACK calls:
    ``bare_compiled`` is the same Pinocchio calls and that kernel, bare, after each publish, and
    ``ratio_vs_bare_compiled`` the node over it: what the node adds to its own math.
    """
    from nasrem.wm.robot import Robot

    robot = Robot.load(cfg["robot"])
    model, data = robot.model, robot.model.createData()
    n = robot.dof
    rng = np.random.default_rng(seed)
    states = rng.uniform(robot.lower * 0.8, robot.upper * 0.8, size=(inner, n))
    rates = rng.uniform(-1.0, 1.0, size=(inner, n))
    with InProcessNodeSet(cfg, "realtime", names=("kinematics",)) as ns:
        _spec, node, _ = ns.nodes[0]
        sp = GlobalDataSystem.attach(ns.gds.name, ns.layout, "sp")
        try:
            w = sp.writer("sp.joint_state")
            v = w.value
            v["valid"][:] = 1
            out = ns.gds.reader("wm.kinematics")
            kin_value = out.new_value()
            tool = robot.tool_id
            kin = node.kin  # type: ignore[attr-defined]
            ee_cz = kin.cz.kind == "end_effector"
            axes = pin.ReferenceFrame.LOCAL if ee_cz else pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            T_ref = kin.T_ref_world.copy()
            R_ref = T_ref[:3, :3].copy()
            ref_is_world = bool(np.array_equal(T_ref, np.eye(4)))
            rotate = not ee_cz and not ref_is_world
            eye = np.eye(n)
            joint_cz = kin.cz.kind == "joint"
            bare_out: dict[str, np.ndarray] = {}

            def bare(q: np.ndarray, qd: np.ndarray) -> None:
                pin.computeJointJacobians(model, data, q)
                M = pin.updateFramePlacement(model, data, tool)
                J = pin.getFrameJacobian(model, data, tool, axes)
                T = M.homogeneous if ref_is_world else T_ref @ M.homogeneous
                if rotate:
                    J = np.vstack([R_ref @ J[:3], R_ref @ J[3:]])
                zdot = qd if joint_cz else J @ qd
                JJt = J @ J.T
                wm = math.sqrt(max(np.linalg.det(JJt), 0.0))
                J_inv = np.linalg.solve(JJt, J).T
                N = eye - J_inv @ J
                bare_out.update(T=T, J=J, J_inv=J_inv, N=N, w=np.array(wm), zdot=zdot)

            from scipy.linalg import get_lapack_funcs

            L_b = np.zeros((6, 6), order="F")
            L_diag = L_b.reshape(-1, order="F")[::7]
            potrf, potrs = get_lapack_funcs(("potrf", "potrs"), (L_b,))
            JJt_b, X_b, J_b, N_b = np.zeros((6, 6)), np.zeros((6, n), order="F"), np.zeros((6, n)), np.zeros((n, n))
            zdot_b = np.zeros(6)
            lapack_out: dict[str, Any] = {}

            w0, lambda_max = node.damping.w0, node.damping.lambda_max  # type: ignore[attr-defined]

            def bare_lapack(q: np.ndarray, qd: np.ndarray) -> None:
                pin.computeJointJacobians(model, data, q)
                M = pin.updateFramePlacement(model, data, tool)
                J = pin.getFrameJacobian(model, data, tool, axes)
                T = M.homogeneous if ref_is_world else np.dot(T_ref, M.homogeneous)
                if rotate:
                    np.dot(R_ref, J[:3], out=J_b[:3])
                    np.dot(R_ref, J[3:], out=J_b[3:])
                    J = J_b
                zdot = qd if joint_cz else np.dot(J, qd, out=zdot_b)
                np.dot(J, J.T, out=JJt_b)
                L_b[...] = JJt_b
                _, info = potrf(L_b, 1, 0, 1)  # lower, clean, overwrite_a: by position, as the node
                wm = math.prod(L_diag.tolist()) if info == 0 else 0.0
                if wm < w0:  # near a singularity: the damped factor, as the node
                    L_b[...] = JJt_b
                    np.add(L_diag, singularity_robust_lambda(wm, w0, lambda_max), out=L_diag)
                    potrf(L_b, 1, 0, 1)
                X_b[...] = J
                potrs(L_b, X_b, 1, 1)  # lower, overwrite_b
                np.dot(X_b.T, J, out=N_b)
                np.subtract(eye, N_b, out=N_b)
                lapack_out.update(T=T, J=J, J_inv=X_b.T, N=N_b, w=wm, zdot=zdot)

            from nasrem.wm.kernels import singularity_robust_inverse

            JJt_c, L_c, J_inv_c, N_c = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((n, 6)), np.zeros((n, n))
            compiled_out: dict[str, Any] = {}

            def bare_compiled(q: np.ndarray, qd: np.ndarray) -> None:
                pin.computeJointJacobians(model, data, q)
                M = pin.updateFramePlacement(model, data, tool)
                J = pin.getFrameJacobian(model, data, tool, axes)
                T = M.homogeneous if ref_is_world else np.dot(T_ref, M.homogeneous)
                if rotate:
                    np.dot(R_ref, J[:3], out=J_b[:3])
                    np.dot(R_ref, J[3:], out=J_b[3:])
                    J = J_b
                zdot = qd if joint_cz else np.dot(J, qd, out=zdot_b)
                wm, _, _ = singularity_robust_inverse(J, w0, lambda_max, JJt_c, L_c, J_inv_c, N_c)
                compiled_out.update(T=T, J=J, J_inv=J_inv_c, N=N_c, w=wm, zdot=zdot)

            tick = [0]

            def publish(i: int) -> None:
                tick[0] += 1
                v["src_tick"] = tick[0]
                v["q"][:] = states[i]
                v["qd"][:] = rates[i]
                w.publish(tick[0], Status.OK)

            # Check: the bare math gives the node's numbers.
            publish(0)
            node.cycle(tick[0], 0)
            out.read(kin_value)
            bare(states[0], rates[0])
            bare_lapack(states[0], rates[0])
            bare_compiled(states[0], rates[0])
            check = {}
            for key, atol in (("T", 1e-9), ("J", 1e-9), ("J_inv", 1e-6), ("N", 1e-6)):
                check[key] = all(
                    bool(np.allclose(kin_value[key], ref[key], atol=atol))
                    for ref in (bare_out, lapack_out, compiled_out)
                )
            clock = time.perf_counter_ns
            for i in range(3 * inner):  # warm-up: caches, first-call paths
                publish(i % inner)
                node.cycle(tick[0], 0)
                bare(states[i % inner], rates[i % inner])
                bare_lapack(states[i % inner], rates[i % inner])
                bare_compiled(states[i % inner], rates[i % inner])
            node_ns: list[float] = []
            bare_ns: list[float] = []
            lapack_ns: list[float] = []
            lapack_hot_ns: list[float] = []
            compiled_ns: list[float] = []
            # Where the node's time goes: its own C_z kinematics and inverse objects, called alone in
            # the same rounds (the rest is reading SP's state, copying into the record, publishing).
            inv = getattr(node, "inverse", None)
            kin_ns: list[float] = []
            inv_ns: list[float] = []
            # The least a node can add to its math: one read of its input (SP's state, just published)
            # and one publish of its output, by the node's own reader and writer.
            read_ns: list[float] = []
            publish_ns: list[float] = []
            for _ in range(rounds):
                total = 0
                for i in range(inner):
                    publish(i)
                    t0 = clock()
                    node.cycle(tick[0], 0)
                    total += clock() - t0
                node_ns.append(total / inner)
                t0 = clock()
                for i in range(inner):
                    bare(states[i], rates[i])
                bare_ns.append((clock() - t0) / inner)
                t0 = clock()
                for i in range(inner):
                    bare_lapack(states[i], rates[i])
                lapack_hot_ns.append((clock() - t0) / inner)
                total = 0
                for i in range(inner):  # each call after SP's publish, as the node's
                    publish(i)
                    t0 = clock()
                    bare_lapack(states[i], rates[i])
                    total += clock() - t0
                lapack_ns.append(total / inner)
                total = 0
                for i in range(inner):
                    publish(i)
                    t0 = clock()
                    bare_compiled(states[i], rates[i])
                    total += clock() - t0
                compiled_ns.append(total / inner)
                total = 0
                for i in range(inner):
                    publish(i)
                    t0 = clock()
                    node.state.poll()  # type: ignore[attr-defined]
                    total += clock() - t0
                read_ns.append(total / inner)
                t0 = clock()
                for _ in range(inner):
                    node.out.publish(tick[0], Status.OK)  # type: ignore[attr-defined]
                publish_ns.append((clock() - t0) / inner)
                if inv is not None:
                    t0 = clock()
                    for i in range(inner):
                        kin.update(states[i], rates[i])
                    t1 = clock()
                    for _ in range(inner):
                        inv.update(kin.J)
                    kin_ns.append((t1 - t0) / inner)
                    inv_ns.append((clock() - t1) / inner)
            # The runtime's bookkeeping per cycle (runner: record_cycle + publish of stats.<node>).
            stats = CycleStats(ns.handles[0].writer(stats_record_name("kinematics")))
            t0 = clock()
            for i in range(rounds * inner):
                stats.record_cycle(20_000, 80_000, 0, True)
                stats.publish(i)
            bookkeeping_ns = (clock() - t0) / (rounds * inner)
            breakdown: dict[str, float] = {}
            if kin_ns:
                t_kin, t_inv = statistics.median(kin_ns), statistics.median(inv_ns)
                breakdown = {
                    "cz_kinematics_update_us": round(t_kin / 1e3, 2),
                    "inverse_update_us": round(t_inv / 1e3, 2),
                    "rest_read_copy_publish_us": round((statistics.median(node_ns) - t_kin - t_inv) / 1e3, 2),
                }
        finally:
            sp.close()
    node_med = statistics.median(node_ns)
    bare_med = statistics.median(bare_ns)
    lapack_med = statistics.median(lapack_ns)
    read_med, publish_med = statistics.median(read_ns), statistics.median(publish_ns)
    return {
        "robot": cfg["robot"],
        "cz": kin.cz.kind,
        "dof": n,
        "node_cycle_us": round(node_med / 1e3, 2),
        "bare_us": round(bare_med / 1e3, 2),
        "ratio": round(node_med / bare_med, 3),
        "bare_lapack_us": round(lapack_med / 1e3, 2),
        "bare_lapack_back_to_back_us": round(statistics.median(lapack_hot_ns) / 1e3, 2),
        "ratio_vs_bare_lapack": round(node_med / lapack_med, 3),
        "bare_compiled_us": round(statistics.median(compiled_ns) / 1e3, 2),
        "ratio_vs_bare_compiled": round(node_med / statistics.median(compiled_ns), 3),
        "read_us": round(read_med / 1e3, 2),
        "publish_us": round(publish_med / 1e3, 2),
        # The ratio of a node that did nothing but the math, one read and one publish.
        "floor_vs_bare_lapack": round((lapack_med + read_med + publish_med) / lapack_med, 3),
        "runtime_bookkeeping_us": round(bookkeeping_ns / 1e3, 2),
        "ratio_with_bookkeeping": round((node_med + bookkeeping_ns) / bare_med, 3),
        "breakdown": breakdown,
        "rounds": rounds,
        "inner": inner,
        "bare_matches_node": check,
    }


# -- the block-triangular inverse against the singularity-robust one ------------------------------------
def bench_inverses(rounds: int, inner: int, seed: int = 0) -> dict[str, Any]:
    """The kinematics support's two J⁻¹ for the PUMA (a tool beyond its spherical wrist), alternating in
    rounds on the same Jacobians away from singularities: the singularity-robust inverse with its
    null-space projector (:class:`~nasrem.wm.inverses.InverseSupport`, a compiled Cholesky) and the
    block-triangular one (:class:`~nasrem.wm.inverses.BlockTriangularInverse`, two 3x3 adjugates); the
    median over rounds of the mean µs per update. → ``ratios.block_triangular_vs_sr``."""
    from nasrem.wm.inverses import BlockTriangularInverse, InverseSupport
    from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
    from nasrem.wm.representations import transform_from_xyz_rpy
    from nasrem.wm.robot import Robot

    robot = Robot.load("puma560")
    desc = robot.description
    assert desc is not None
    centre = desc.wrist_centre()
    assert centre is not None
    T_ee = transform_from_xyz_rpy([0.0, 0.0, 0.1], [0.0, 0.0, 0.0])
    kin = CzKinematics(robot, CoordinateSystem.for_robot(robot, "world", T_ee=T_ee))
    X = desc.link_in_joint(5) @ T_ee
    r_tool = X[:3, :3].T @ (X[:3, 3] - centre)
    sr, bt = InverseSupport(6, 6), BlockTriangularInverse()
    rng = np.random.default_rng(seed)
    cases: list[tuple[np.ndarray, np.ndarray]] = []
    while len(cases) < inner:
        kin.update(rng.uniform(-2.5, 2.5, 6), np.zeros(6))
        r = kin.T[:3, :3] @ r_tool
        if bt.update(kin.J, r):
            cases.append((kin.J.copy(), r))
    worst = max(float(np.abs(bt.J_inv - np.linalg.inv(J)).max()) for J, r in cases[:5] if bt.update(J, r))
    times: dict[str, list[float]] = {"singularity_robust": [], "block_triangular": []}
    clock = time.perf_counter_ns
    for _ in range(rounds):
        t0 = clock()
        for J, _r in cases:
            sr.update(J)
        t1 = clock()
        for J, r in cases:
            bt.update(J, r)
        t2 = clock()
        times["singularity_robust"].append((t1 - t0) / inner / 1e3)
        times["block_triangular"].append((t2 - t1) / inner / 1e3)
    med = {k: round(statistics.median(v), 2) for k, v in times.items()}
    return {
        "us_per_update": med,
        "ratio": round(med["block_triangular"] / med["singularity_robust"], 3),
        "max_abs_difference_from_numpy_inverse": worst,
    }
