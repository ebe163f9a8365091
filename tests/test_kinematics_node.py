"""The kinematics support node on a real global data system, in process: what it publishes per cycle.

The node writes some fields only when they change (C_z's kind, the zeroed wrench when the wrist has no
valid reading); these tests check that the record still says the right thing after each change, and
that its terms are those of CzKinematics and InverseSupport called directly.
"""

from __future__ import annotations

import numpy as np
import pytest

from nasrem.config import load_config
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.vocabulary import CZ_KINDS
from nasrem.wm.contact_wrench import ContactWrench
from nasrem.wm.inverses import InverseSupport
from nasrem.wm.kinematics import CoordinateSystem, CzKinematics
from nasrem.wm.representations import transform_from_xyz_rpy


@pytest.fixture
def puma_node():
    """(node, sp handle, executor handle, reader of wm.kinematics) for the PUMA demo's kinematics node."""
    cfg = load_config("configs/puma.yaml")
    with InProcessNodeSet(cfg, "lockstep", names=("kinematics",)) as ns:
        sp = GlobalDataSystem.attach(ns.gds.name, ns.layout, "sp")
        td = GlobalDataSystem.attach(ns.gds.name, ns.layout, "executor")
        try:
            yield ns.nodes[0][1], sp, td, ns.gds.reader("wm.kinematics"), cfg
        finally:
            sp.close()
            td.close()


def test_the_published_terms_follow_the_state_the_wrist_and_a_change_of_C_z(puma_node) -> None:
    node, sp, td, reader, cfg = puma_node
    state, wrist, params = sp.writer("sp.joint_state"), sp.writer("sp.wrist"), td.writer("td.params")
    out = reader.new_value()
    robot = node.robot
    k = cfg["wm"]["kinematics"]
    rng = np.random.default_rng(5)
    tick = 0

    def step(q: np.ndarray, qd: np.ndarray, wrench: np.ndarray | None) -> None:
        nonlocal tick
        tick += 1
        state.value["src_tick"] = tick
        state.value["q"][:] = q
        state.value["qd"][:] = qd
        state.publish(tick, Status.OK, tick)
        wrist.value["src_tick"] = tick
        wrist.value["valid"] = wrench is not None
        wrist.value["wrench"][:] = 0.0 if wrench is None else wrench
        wrist.publish(tick, Status.OK, tick)
        node.cycle(tick, tick)
        reader.read(out)

    def expect(cz: CoordinateSystem, q: np.ndarray, qd: np.ndarray, wrench: np.ndarray | None) -> None:
        kin, inv = CzKinematics(robot, cz), InverseSupport(6, robot.dof, k["w0"], k["lambda_max"])
        kin.update(q, qd)
        if wrench is not None:  # the tool's wrench on the environment at C_z's tool point
            at_point = ContactWrench(robot, cz.T_ee).compute(wrench, kin.T_world[:3, :3], np.zeros(6))
            kin.wrench_in_cz(at_point, out=kin.wrench)
        inv.update(kin.J)
        assert int(out["src_tick"]) == tick and int(out["cz_kind"]) == CZ_KINDS[cz.kind]
        np.testing.assert_array_equal(out["q"], q)
        np.testing.assert_array_equal(out["T"], kin.T)
        np.testing.assert_array_equal(out["J"], kin.J)
        np.testing.assert_array_equal(out["z_dot"][: kin.z_dot.size], kin.z_dot[:6])
        np.testing.assert_array_equal(out["J_inv"], inv.J_inv)
        np.testing.assert_array_equal(out["N"], inv.N)
        assert float(out["manipulability"]) == inv.w and float(out["damping"]) == inv.lam
        assert bool(out["wrench_valid"]) == (wrench is not None)
        np.testing.assert_allclose(out["wrench"], kin.wrench if wrench is not None else np.zeros(6), rtol=0, atol=1e-12)

    cz = node.kin.cz
    for wrench in [None, rng.normal(size=6), rng.normal(size=6), None, None, rng.normal(size=6)]:
        q, qd = rng.uniform(robot.lower * 0.8, robot.upper * 0.8), rng.normal(size=6)
        step(q, qd, wrench)
        expect(cz, q, qd, wrench)
    # TD selects another C_z: world, with its own T_w and T_ee.
    T_w = transform_from_xyz_rpy([0.2, -0.1, 0.3], [0.1, 0.0, 0.4])
    T_ee = transform_from_xyz_rpy([0.0, 0.0, 0.1], [0.0, 0.2, 0.0])
    params.value["cz_kind"] = CZ_KINDS["world"]
    params.value["T_w"][:] = T_w
    params.value["T_ee"][:] = T_ee
    params.value["task_rows"][:] = 1
    params.publish(tick, Status.OK, tick)
    cz = CoordinateSystem("world", T_w, T_ee)
    for wrench in [rng.normal(size=6), None]:
        q, qd = rng.uniform(robot.lower * 0.8, robot.upper * 0.8), rng.normal(size=6)
        step(q, qd, wrench)
        expect(cz, q, qd, wrench)
