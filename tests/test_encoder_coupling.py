"""Coupled joints (fig. 6): the actuator-to-joint coupling C is data in the robot's sensor sheet. The plant
turns joint angles into motor counts with its own inverse of C; SP maps the counts back with the world
model's transmission (nasrem.wm.actuators). They share no code beyond the sheet, so a coupling missing
on either side shows. Tolerance: the joints' quantisation (2π / (G cpr) ≈ 1e-6 rad on the PUMA)."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.description.robot_description import RobotDescription
from nasrem.description.sensors import EncoderSheet
from nasrem.errors import ConfigError
from nasrem.hw.sim_arm import PlantOptions, SimulatedArm
from nasrem.inprocess import InProcessNodeSet
from nasrem.wm.actuators import ActuatorTransmission
from nasrem.yaml_file import read_yaml

ROOT = Path(__file__).resolve().parents[1]
#: A PUMA-style wrist: motor 5's turn also turns joint 6 (its motor drives through joint 5's housing),
#: and motor 4's turns joints 5 and 6 a little.
COUPLING = np.eye(6)
COUPLING[5, 4] = -0.6
COUPLING[4, 3] = 0.1
COUPLING[5, 3] = 0.05
Q = np.array([0.3, -0.4, 0.6, 0.8, 0.7, -0.3])


def coupled_puma() -> RobotDescription:
    desc = RobotDescription.load("puma560")
    sheet = dataclasses.replace(desc.sensors, encoders=EncoderSheet(65536, tuple(map(tuple, COUPLING.tolist()))))
    return dataclasses.replace(desc, sensors=sheet)


def _counts(desc: RobotDescription) -> np.ndarray:
    arm = SimulatedArm(desc, PlantOptions(), Q)
    arm.sense()
    return arm.counts.astype(float)


def _transmission(desc: RobotDescription, coupling: np.ndarray | None) -> ActuatorTransmission:
    return ActuatorTransmission([lk.motor.gear_ratio for lk in desc.links], coupling)


def test_sp_reads_the_coupled_plants_joint_angles_back_through_the_sheets_coupling() -> None:
    desc = coupled_puma()
    q = _transmission(desc, COUPLING).counts_to_joint(_counts(desc), 65536.0)
    step = np.abs(2 * np.pi / (65536.0 * np.array([lk.motor.gear_ratio for lk in desc.links])))
    assert np.abs(q - Q).max() <= 2 * step.max()
    # The plant's motors are not its joints: motor 6 stands where joint 6 plus 0.6 of joint 5 is.
    uncoupled = _counts(RobotDescription.load("puma560"))
    assert uncoupled[5] != _counts(desc)[5] and uncoupled[:3].tolist() == _counts(desc)[:3].tolist()


def test_a_coupling_missing_on_one_side_shows() -> None:
    desc = coupled_puma()
    wrong = _transmission(desc, None).counts_to_joint(_counts(desc), 65536.0)
    assert abs(wrong[5] - Q[5]) > 0.3  # joint 6 off by 0.6 of joint 5's angle, plus joint 4's share


def test_the_coupling_is_read_from_the_robot_yaml_and_checked() -> None:
    data = read_yaml(ROOT / "robots" / "puma560" / "puma560.yaml")
    data = copy.deepcopy(data)
    data.setdefault("sensors", {}).setdefault("encoders", {})["coupling"] = COUPLING.tolist()
    desc = RobotDescription.from_dict(data)
    assert np.array_equal(np.array(desc.sensors.encoders.coupling), COUPLING)
    for bad, match in [
        (np.zeros((6, 6)).tolist(), "invertible"),
        (np.eye(5).tolist(), "6 rows of 6 numbers"),
        ([[1, 0, 0, 0, 0], *np.eye(6)[1:].tolist()], r"coupling\[0\]"),
    ]:
        data["sensors"]["encoders"]["coupling"] = bad
        with pytest.raises(ConfigError, match=match) as err:
            RobotDescription.from_dict(data)
        assert "sensors.encoders.coupling" in str(err.value)


def test_a_lockstep_run_of_the_coupled_puma_reads_its_joints_as_the_uncoupled_one() -> None:
    """The node set end to end over 0.6 s of the demo's motion: SP's raw joint angles (hist.sp q_raw) from
    the coupled plant's counts are the plant's true angles (hist.hw q_true) within the quantisation, as
    for independent joints."""
    errors = {}
    for name, robot in [("independent", "puma560"), ("coupled", None)]:
        cfg = load_config(ROOT / "configs" / "puma.yaml", ["clock=lockstep"])
        if robot is None:
            cfg["robot"] = {"description": "puma560", "sensors": {"encoders": {"coupling": COUPLING.tolist()}}}
        with InProcessNodeSet(cfg, "lockstep") as ns:
            hw, sp = (ns.gds.ring_reader(r, start="oldest") for r in ("hist.hw", "hist.sp"))
            for k in range(600):
                ns.step(k)
            hw_rows, sp_rows = hw.new_buffer(1024), sp.new_buffer(1024)
            n_hw, _ = hw.read_new(hw_rows)
            n_sp, _ = sp.read_new(sp_rows)
        true = {int(r["tick"]): r["q_true"] for r in hw_rows[:n_hw]}
        errors[name] = max(float(np.abs(r["q_raw"] - true[int(r["tick"])]).max()) for r in sp_rows[:n_sp])
        assert n_sp > 500
    assert errors["coupled"] < 1e-5 and errors["independent"] < 1e-5, errors
