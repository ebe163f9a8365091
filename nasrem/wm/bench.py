"""Per-call cost of the world-model terms from Python, next to the bare library call (NIST TN 1258 §4.2).

:func:`measure_world_model` times each term for each robot: the nasrem call (the ``Robot`` API that
returns fresh arrays, and the preallocated support class the processes use) and the bare Pinocchio (or
numpy) call it wraps, interleaved round by round so that both see the same machine load. Each figure
is the median over rounds of the mean time per call in a round [ns]; the ratio nasrem / bare is what
to read, since absolute times on shared machines are noisy. :func:`format_report` prints the table
with the machine it ran on and, for context, the note's operation counts for inverse dynamics.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pinocchio as pin

import nasrem
from nasrem.wm import inverses
from nasrem.wm.dynamics import DynamicsSupport
from nasrem.wm.opspace import OperationalSpaceSupport

#: Operation counts the note quotes for inverse dynamics (§4.2, "Computational Considerations").
NOTE_COUNTS = {
    "recursive Newton-Euler, 6 DOF [HOL80, KHO86]": {"multiplications": 852, "additions": 738},
    "symbolic (Burdick), PUMA 560 [BUR86]": {"multiplications": 401, "additions": 254},
}

DAMPING = 1e-3  # λ of the damped inverse Jᵀ (J Jᵀ + λ I)⁻¹ timed here


def _time_pair(
    nasrem_call: Callable[[], object], bare_call: Callable[[], object], rounds: int, inner: int
) -> tuple[float, float]:
    """Median ns per call of both callables, alternating them round by round."""
    a: list[float] = []
    b: list[float] = []
    clock = time.perf_counter_ns
    for fn in (nasrem_call, bare_call):  # warm-up
        for _ in range(inner):
            fn()
    for _ in range(rounds):
        t0 = clock()
        for _ in range(inner):
            nasrem_call()
        t1 = clock()
        for _ in range(inner):
            bare_call()
        t2 = clock()
        a.append((t1 - t0) / inner)
        b.append((t2 - t1) / inner)
    return statistics.median(a), statistics.median(b)


def _cases(robot: nasrem.Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> list[tuple[str, str, Any, str, Any]]:
    """(term, nasrem label, nasrem call, bare label, bare call) for one robot and state."""
    model, data = robot.model, robot.model.createData()
    tool = robot.tool_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    J = robot.jacobian(q)
    eye = np.eye(J.shape[0])
    dyn = DynamicsSupport(robot)
    ops = OperationalSpaceSupport(robot)

    def bare_lambda() -> np.ndarray:
        Minv = pin.computeMinverse(model, data, q)
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        Jb = pin.computeFrameJacobian(model, data, q, tool, lwa)
        return np.linalg.inv(Jb @ Minv @ Jb.T)

    def bare_dynamics() -> None:
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.computeGeneralizedGravity(model, data, q)

    return [
        ("FK", "robot.forward_kinematics", lambda: robot.forward_kinematics(q),
         "pin.framesForwardKinematics", lambda: pin.framesForwardKinematics(model, data, q)),
        ("Jacobian", "robot.jacobian", lambda: robot.jacobian(q),
         "pin.computeFrameJacobian", lambda: pin.computeFrameJacobian(model, data, q, tool, lwa)),
        ("pseudoinverse", "inverses.pseudoinverse", lambda: inverses.pseudoinverse(J),
         "np.linalg.pinv (SVD)", lambda: np.linalg.pinv(J)),
        ("damped inverse", "inverses.damped_inverse", lambda: inverses.damped_inverse(J, DAMPING),
         "Jᵀ inv(J Jᵀ + λI) (numpy)", lambda: J.T @ np.linalg.inv(J @ J.T + DAMPING * eye)),
        ("RNEA", "robot.inverse_dynamics", lambda: robot.inverse_dynamics(q, qd, qdd),
         "pin.rnea", lambda: pin.rnea(model, data, q, qd, qdd)),
        ("CRBA", "robot.inertia", lambda: robot.inertia(q),
         "pin.crba", lambda: pin.crba(model, data, q)),
        ("Coriolis", "robot.coriolis", lambda: robot.coriolis(q, qd),
         "pin.computeCoriolisMatrix", lambda: pin.computeCoriolisMatrix(model, data, q, qd)),
        ("gravity", "robot.gravity", lambda: robot.gravity(q),
         "pin.computeGeneralizedGravity", lambda: pin.computeGeneralizedGravity(model, data, q)),
        ("A, C, b, g, friction", "DynamicsSupport.update", lambda: dyn.update(q, qd),
         "crba + coriolis + gravity", bare_dynamics),
        ("tau_model", "DynamicsSupport.compute_tau_model", lambda: dyn.compute_tau_model(q, qd, qdd),
         "pin.rnea", lambda: pin.rnea(model, data, q, qd, qdd)),
        ("Lambda (+mu, p, J_bar, N)", "OperationalSpaceSupport.update", lambda: ops.update(q, qd),
         "Minverse + Jacobian + inv(J A⁻¹ Jᵀ)", bare_lambda),
    ]  # fmt: skip


def measure_world_model(
    robots: Sequence[str] = ("puma560", "panda"), rounds: int = 200, inner: int = 50, seed: int = 0
) -> dict[str, Any]:
    """Time every term for every robot; returns a dict (machine, per-robot rows, the note's counts).

    Each row: ``term``, ``nasrem`` / ``bare`` labels, ``nasrem_ns`` / ``bare_ns`` (median ns per call)
    and ``ratio`` = nasrem_ns / bare_ns.
    """
    if rounds < 1 or inner < 1:
        raise ValueError(f"rounds and inner must be >= 1, got {rounds}, {inner}")
    rng = np.random.default_rng(seed)
    results: dict[str, Any] = {"machine": machine_info(), "rounds": rounds, "inner": inner, "robots": {}}
    for name in robots:
        robot = nasrem.load_robot(name)
        q = rng.uniform(robot.lower, robot.upper)
        qd, qdd = rng.uniform(-1.0, 1.0, (2, robot.dof))
        rows = []
        for term, n_label, n_call, b_label, b_call in _cases(robot, q, qd, qdd):
            n_ns, b_ns = _time_pair(n_call, b_call, rounds, inner)
            rows.append(
                {
                    "term": term,
                    "nasrem": n_label,
                    "nasrem_ns": n_ns,
                    "bare": b_label,
                    "bare_ns": b_ns,
                    "ratio": n_ns / b_ns,
                }
            )
        results["robots"][name] = {"dof": robot.dof, "rows": rows}
    results["note_counts"] = NOTE_COUNTS
    return results


def machine_info() -> dict[str, str]:
    """Where the numbers were measured."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
    }


def format_report(results: dict[str, Any]) -> str:
    """The results as a plain-text table."""
    m = results["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores, {m['platform']}",
        f"python {m['python']}, pinocchio {m['pinocchio']}, numpy {m['numpy']}; "
        f"median of {results['rounds']} rounds x {results['inner']} calls, ns per call",
    ]
    for name, entry in results["robots"].items():
        lines.append("")
        lines.append(f"{name} ({entry['dof']} DOF)")
        lines.append(f"  {'term':<26} {'nasrem call':<34} {'ns':>8}   {'bare call':<36} {'ns':>8}  {'ratio':>5}")
        for r in entry["rows"]:
            lines.append(
                f"  {r['term']:<26} {r['nasrem']:<34} {r['nasrem_ns']:>8.0f}   {r['bare']:<36} {r['bare_ns']:>8.0f}"
                f"  {r['ratio']:>5.2f}"
            )
    lines.append("")
    lines.append("for context, the note's inverse-dynamics operation counts (§4.2):")
    for label, c in results["note_counts"].items():
        lines.append(f"  {label}: {c['multiplications']} multiplications, {c['additions']} additions")
    for name, entry in results["robots"].items():
        rnea = next(r for r in entry["rows"] if r["term"] == "RNEA")
        if entry["dof"] == 6:
            ops = NOTE_COUNTS["recursive Newton-Euler, 6 DOF [HOL80, KHO86]"]
            total = ops["multiplications"] + ops["additions"]
            lines.append(
                f"  {name}: bare pin.rnea from Python {rnea['bare_ns']:.0f} ns = {rnea['bare_ns'] / total:.2f} ns per "
                f"operation of the note's count (mostly Python-call overhead)"
            )
    return "\n".join(lines)
