"""Write ``robots/puma560_wl/puma560_wl.yaml``: the PUMA 560 of ``robots/puma560`` in Whitney–Lozinski form.

The W-L link frames are the standard DH ones turned about their x axis, F_i = D_i Rx(π/2), so that
F_{i-1}'s y axis is joint i's (DH: z_{i-1}). Then W_i(q) = F_{i-1}⁻¹ F_i = Rx(-π/2) A_i(q) Rx(π/2), and
since Rx(-π/2) Rz(q) Rx(π/2) = Ry(q), joint i's variable adds to the W parameter θ_i of
W_i(0) = Rx(-π/2) A_i(0) Rx(π/2) (nasrem.wm.dh.w_params_from_transform). Link inertials are moved into
F_i (com and inertia rotated by Rx(-π/2)), the base is F_0 = T_w Rx(π/2), the tool in F_N is
Rx(-π/2) T_ee. Motors, limits and the sensor sheet are the DH PUMA's. ``tests/test_whitney_lozinski.py``
checks the result against the DH PUMA (FK, Jacobian, dynamics, the plant).

    .venv/bin/python scripts/whitney_lozinski_puma.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from nasrem.description.robot_description import RobotDescription
from nasrem.wm.dh import dh_standard, w_params_from_transform
from nasrem.wm.representations import matrix_to_rpy

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "robots" / "puma560_wl" / "puma560_wl.yaml"


def rx(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def num(x: float) -> str:
    """A number to 15 decimals (exact where the transform is), without a negative zero."""
    return repr(round(float(x), 15) + 0.0)


def fmt(values: np.ndarray | list[float] | tuple[float, ...]) -> str:
    return "[" + ", ".join(num(v) for v in np.asarray(values).ravel()) + "]"


def pose(T: np.ndarray) -> str:
    return f"{{xyz: {fmt(T[:3, 3])}, rpy: {fmt(matrix_to_rpy(T[:3, :3]))}}}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(OUT), help="the YAML to write (default: %(default)s)")
    out = Path(parser.parse_args().out)
    dh = RobotDescription.load("puma560")
    to_f, from_f = rx(np.pi / 2), rx(-np.pi / 2)
    lines = [
        "# PUMA 560 in Whitney-Lozinski form (NIST TN 1258 §5.1), made from robots/puma560 by",
        "# scripts/whitney_lozinski_puma.py: link frames F_i = D_i Rx(pi/2) of the standard DH frames D_i.",
        "# tests/test_whitney_lozinski.py holds it equal to the DH PUMA. See README.md beside this file.",
        "name: puma560_wl",
        "convention: whitney_lozinski",
        f"gravity: {fmt(dh.gravity)}",
        f"base: {pose(dh.T_world_base @ to_f)}",
        f"tool: {pose(from_f @ dh.T_flange_tool)}",
        "links:",
    ]
    R = from_f[:3, :3]
    for lk in dh.links:
        theta, y, z, phi, omega, psi = w_params_from_transform(
            from_f @ dh_standard(lk.a, lk.alpha, lk.d, lk.theta) @ to_f
        )
        inertia = R @ lk.inertia_matrix @ R.T
        tensor = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[1, 2], inertia[0, 2]]
        m = lk.motor
        lines += [
            "  - joint: revolute",
            f"    theta: {num(theta)}",
            f"    y: {num(y)}",
            f"    z: {num(z)}",
            f"    phi: {num(phi)}",
            f"    omega: {num(omega)}",
            f"    psi: {num(psi)}",
            f"    limits: {fmt(list(lk.limits or ()))}",
            f"    mass: {lk.mass!r}",
            f"    com: {fmt(R @ np.asarray(lk.com))}",
            f"    inertia: {fmt(tensor)}",
            f"    motor: {{inertia: {m.inertia!r}, gear_ratio: {m.gear_ratio!r}, viscous: {m.viscous!r}, "
            f"coulomb: {fmt(list(m.coulomb))}, torque_limit: {m.torque_limit!r}}}",
        ]
        for key in ("velocity_limit", "acceleration_limit"):
            if getattr(lk, key) is not None:
                lines.append(f"    {key}: {getattr(lk, key)!r}")
    out.parent.mkdir(exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
