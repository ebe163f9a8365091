"""The operator's Cartesian set point from C_o into C_z, for job assignment (§2.2, §2.4.1, §4.1.2).

Both systems are of the ``world`` kind and differ in their frames: C_o's reference frame sits at
T_w,o from the robot's base and its tool point at T_ee,o from the flange; C_z's at T_w,z and T_ee,z.
For the same arm the two tool poses are related by constant transforms on either side,

    T_z = A T_o B,   A = T_w,z T_w,o⁻¹ (reference frames),   B = T_ee,o⁻¹ T_ee,z (tool points),

and the tool point's twist and acceleration (reference-frame axes, [v; ω]) by the rigid-body
relations of a point ρ = R_o r_B away from C_o's tool point (r_B: B's translation, in C_o's tool axes):

    ω_z = R_A ω_o,   v_z = R_A (v_o + ω_o × ρ),
    α_z = R_A α_o,   a_z = R_A (a_o + α_o × ρ + ω_o × (ω_o × ρ)).

The operator's selection R_o is a projection in C_o's axes: in C_z's it is R_A S R_Aᵀ.
Arrays are preallocated; :meth:`OperatorMapping.map` does not allocate but for small temporaries.
"""

from __future__ import annotations

import numpy as np

from nasrem.wm.representations import invert_transform


class OperatorMapping:
    """C_o → C_z for two world systems (module docstring); ``identity`` when their frames agree."""

    def __init__(self) -> None:
        self.A = np.eye(4)
        self.B = np.eye(4)
        self.identity = True
        self.T = np.eye(4)
        self.xd = np.zeros(6)
        self.xdd = np.zeros(6)
        self.P = np.eye(3)

    def set_frames(self, T_w_o: np.ndarray, T_ee_o: np.ndarray, T_w_z: np.ndarray, T_ee_z: np.ndarray) -> None:
        """The frames of C_o and C_z (4x4: the base in each reference frame, each tool point in the flange)."""
        self.A[:] = T_w_z @ invert_transform(T_w_o)
        self.B[:] = invert_transform(T_ee_o) @ T_ee_z
        self.identity = bool(np.array_equal(self.A, np.eye(4)) and np.array_equal(self.B, np.eye(4)))

    def map(self, T_o: np.ndarray, xd_o: np.ndarray, xdd_o: np.ndarray) -> None:
        """The set point (T_o, [v; ω], [a; α] in C_o) into ``T``, ``xd``, ``xdd`` (in C_z)."""
        R_A = self.A[:3, :3]
        np.matmul(self.A, T_o @ self.B, out=self.T)
        rho = T_o[:3, :3] @ self.B[:3, 3]
        w, alpha = xd_o[3:], xdd_o[3:]
        self.xd[:3] = R_A @ (xd_o[:3] + np.cross(w, rho))
        self.xd[3:] = R_A @ w
        self.xdd[:3] = R_A @ (xdd_o[:3] + np.cross(alpha, rho) + np.cross(w, np.cross(w, rho)))
        self.xdd[3:] = R_A @ alpha

    def selection(self, rows: np.ndarray) -> np.ndarray:
        """The 3x3 projection in C_z's axes of the selection ``rows`` (3,) in C_o's: R_A diag(rows) R_Aᵀ."""
        R_A = self.A[:3, :3]
        np.matmul(R_A * rows, R_A.T, out=self.P)
        return self.P
