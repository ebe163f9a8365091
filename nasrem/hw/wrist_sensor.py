"""The wrist force/torque sensor's data sheet: its strain-gauge calibration matrix R_w (§3, §4.1.3).

Shared by the simulated arm (which synthesises gauge readings from MuJoCo's wrench) and by Sensory
Processing (which turns readings back into a wrench, F = R_w W), as a real sensor's calibration sheet
is shared by its vendor and its user.
"""

from __future__ import annotations

from nasrem.wm.forces import StrainGaugeWrist, default_gauge_calibration

N_GAUGES = 8
#: The "manufactured" sensor: the ideal Maltese cross perturbed deterministically by this seed.
CALIBRATION_SEED = 7


def wrist_sensor() -> StrainGaugeWrist:
    """The shipped 8-gauge wrist sensor model."""
    return StrainGaugeWrist(default_gauge_calibration(N_GAUGES, seed=CALIBRATION_SEED))
