"""The bench's printed report: each section's figures and every goal met or missed."""

from __future__ import annotations

from typing import Any

from nasrem.bench.adaptation import format_adaptation
from nasrem.bench.force import format_force
from nasrem.bench.goals import SERVO_CHAIN
from nasrem.bench.machine import _f
from nasrem.bench.viewer import format_viewer


def format_report(r: dict[str, Any]) -> str:
    """The report as text tables, with the machine it ran on."""
    m = r["machine"]
    lines = [
        f"machine: {m.get('cpu')}, {m.get('cores')} cores ({m.get('affinity')} usable), {m.get('machine')}, "
        f"Linux {m.get('kernel')}, Python {m.get('python')}, numpy {m.get('numpy')}, "
        f"load {m.get('load_avg_1m', 0):.2f} "
        f"at start, {r.get('load_avg_1m_end', 0):.2f} at end",
        f"config: {r.get('config')}; repeats {r['plan']['repeats']}; took {r.get('elapsed_s')} s "
        f"({', '.join(f'{k} {v:g}' for k, v in r.get('section_s', {}).items())})",
        "",
        "kinematics support cycle (real node, real segment, in process) vs bare Pinocchio/numpy [us]:",
    ]
    for k in r["kinematics"]:
        ok = "same results" if all(k["bare_matches_node"].values()) else f"MISMATCH {k['bare_matches_node']}"
        lines.append(
            f"  {k['robot']:<10} C_z {k['cz']:<12} node {k['node_cycle_us']:7.1f}  bare {k['bare_us']:7.1f}  "
            f"ratio {k['ratio']:5.2f}  (+ runtime bookkeeping {k['runtime_bookkeeping_us']:.1f} us: "
            f"{k['ratio_with_bookkeeping']:.2f}); {ok}"
        )
        if "bare_lapack_us" in k:
            lines.append(
                f"  {'':<10} the math as LAPACK calls from Python, bare: {k['bare_lapack_us']:.1f} us after each "
                f"publish, {k.get('bare_lapack_back_to_back_us', float('nan')):.1f} back to back "
                f"(node / the first {k['ratio_vs_bare_lapack']:.2f})"
            )
        if "bare_compiled_us" in k:
            lines.append(
                f"  {'':<10} the node's own math (Pinocchio and the compiled inverse), bare: "
                f"{k['bare_compiled_us']:.1f} us (node / it {k['ratio_vs_bare_compiled']:.2f}: reading, copying, "
                "publishing)"
            )
        if "floor_vs_bare_lapack" in k:
            lines.append(
                f"  {'':<10} one read of SP's state {k['read_us']:.1f} us, one publish {k['publish_us']:.1f} us: "
                f"the math and those alone would be {k['floor_vs_bare_lapack']:.2f} of the bare calls"
            )
        if k.get("breakdown"):
            b = k["breakdown"]
            lines.append(
                f"  {'':<10} of which C_z kinematics {b['cz_kinematics_update_us']:.1f}, inverse "
                f"{b['inverse_update_us']:.1f}, reading/copying/publishing {b['rest_read_copy_publish_us']:.1f}"
            )
    if r.get("inverses"):
        inv = r["inverses"]
        us = inv["us_per_update"]
        lines.append(
            f"  PUMA J⁻¹ per update: singularity-robust {us['singularity_robust']:.1f} us, block-triangular "
            f"{us['block_triangular']:.1f} us (ratio {inv['ratio']:.2f}; equal to numpy's inverse within "
            f"{inv['max_abs_difference_from_numpy_inverse']:.1e})"
        )
    nc = r["node_cycles"]
    lines += ["", f"per-node cycle cost, whole node set stepped in one process ({nc['ticks']} ticks) [us]:"]
    lines.append(f"  {'node':<12}{'p50':>8}{'p99':>8}{'mean':>8}   p50 paced at the servo rate")
    paced = nc.get("paced_p50_us", {})
    for name, v in nc["nodes"].items():
        lines.append(
            f"  {name:<12}{v['p50_us']:>8.1f}{v['p99_us']:>8.1f}{v['mean_us']:>8.1f}   {_f(paced.get(name), '.1f'):>8}"
        )
    lines.append(
        f"  servo chain (sp + kinematics + executor) p50 {nc['servo_chain_p50_us']:.1f} us; "
        f"one process would step {nc['one_process_ticks_per_s']:.0f} ticks/s"
    )
    g = r["gds"]
    lines += [
        "",
        "GDS vs multiprocessing.Pipe (p50 per repeat, median [min..max]; PM-QoS CPU latency request "
        f"{'held' if g.get('cpu_dma_latency_held') else 'not held'}):",
        f"  GDS hand-off {_f(g['gds_handoff_us_p50']['median'])} us [{_f(g['gds_handoff_us_p50']['min'])}.."
        f"{_f(g['gds_handoff_us_p50']['max'])}], Pipe round trip {_f(g['pipe_rtt_us_p50']['median'])} us; "
        f"ratio {_f(g['ratio']['median'])} [{_f(g['ratio']['min'])}..{_f(g['ratio']['max'])}]; "
        f"record write {g['record_write_us_p50']} us, read {g['record_read_us_p50']} us",
        f"  (a reader spinning on the record instead of blocking: hand-off "
        f"{_f(g['gds_handoff_spinning_reader_us']['p50_us'])} us p50, "
        f"{_f(g['gds_handoff_spinning_reader_us']['p99_us'])} us p99; ratio {_f(g['ratio_spinning_reader'])})",
    ]
    if "ratio_vs_python_futex" in g:
        lines.append(
            f"  a bare Python futex hand-off (the interpreter's floor) {_f(g['python_futex_handoff_us_p50']['median'])}"
            f" us; the GDS's over it {_f(g['ratio_vs_python_futex']['median'])} "
            f"[{_f(g['ratio_vs_python_futex']['min'])}..{_f(g['ratio_vs_python_futex']['max'])}]"
        )
    ls = r["lockstep"]
    cps = ls["cycles_per_s"]
    lines += [
        "",
        f"lockstep node set: {_f(cps['median'], '.0f')} servo cycles/s "
        f"[{_f(cps['min'], '.0f')}..{_f(cps['max'], '.0f')}] "
        f"(start-up excluded; {ls['duration_s']} s simulated per repeat)",
    ]
    probe = r["machine"].get("interpreter_probe_ns")
    if probe and "lockstep_vs_inprocess" in r.get("ratios", {}):
        lines.append(
            f"  {r['ratios']['lockstep_vs_inprocess']:.2f} of the same nodes stepped in one process, median of "
            f"each run's against the means of the references before and after it "
            f"({' / '.join(f'{x:.0f}' for x in ls['one_process_ticks_per_s'])} ticks/s; runs "
            f"{' / '.join(f'{x:.2f}' for x in ls['vs_inprocess'])}); cycles/s × the interpreter probe "
            f"({' / '.join(f'{x:g}' for x in ls['interpreter_probe_ns'])} ns per x += 1): "
            f"{r['ratios']['lockstep_cycles_x_probe_ns']:.0f}"
        )
    rt_ = r["realtime"]
    ref = rt_["reference"]
    lines += [
        "",
        f"real time at {rt_['servo_rate_hz']:g} Hz, {rt_['duration_s']} s per repeat, reference {ref}"
        + ("" if rt_["cyclictest_available"] else " (cyclictest is not installed: apt-get install rt-tests)"),
    ]
    lines.append(
        f"  {'run':<4}{'exec late p50/p99':>20}{'cyclictest p50/p99':>20}{'py loop p50/p99':>18}{'miss%':>8}"
        f"{'maxrow':>7}{'s2t p50/p99':>15}{'load':>6}"
    )
    for i, run_ in enumerate(rt_["runs"]):
        lat = run_["executor_lateness_us"] or {}
        ct = run_["cyclictest"] or {}
        pl = run_["python_sleep_loop"] or {}
        s2t = run_["sensor_to_torque_us"] or {}
        lines.append(
            f"  {i + 1:<4}{_f(lat.get('p50'), '.0f'):>9}/{_f(lat.get('p99'), '.0f'):<10}"
            f"{_f(ct.get('p50_us'), '.0f'):>9}/{_f(ct.get('p99_us'), '.0f'):<10}"
            f"{_f(pl.get('p50_us'), '.0f'):>8}/{_f(pl.get('p99_us'), '.0f'):<9}"
            f"{100 * (run_['executor_miss_rate'] or 0):>8.2f}{_f(run_['executor_max_consecutive_misses']):>7}"
            f"{_f(s2t.get('p50'), '.0f'):>7}/{_f(s2t.get('p99'), '.0f'):<7}{run_['load_avg_1m']:>6.1f}"
        )
        if run_.get("cyclictest_error"):
            lines.append(f"      cyclictest: {run_['cyclictest_error']}")
    al = rt_.get("cyclictest_alone")
    if al:
        lines.append(
            f"  cyclictest alone before the node set (the host's floor now): p50 {al['p50_us']:.0f} us, p99 "
            f"{al['p99_us']:.0f} us, {100 * al['over_1ms'] / al['samples']:.2f} % of wake-ups > 1 ms; executor "
            f"p99 / that: {_f(rt_['ratio_lateness_p99_vs_cyclictest_alone']['median'])}"
        )
    ch, rs = rt_["startup_budget_chain_us"], rt_["ratio_s2t_vs_chain_median"]
    lines.append(
        f"  start-up budget's measure: servo chain {ch['p50']:.0f} us per cycle in one process (p95 {ch['p95']:.0f}); "
        f"sensor-to-torque in the run / that: p50 {_f(rs['p50']['median'])}, p99 {_f(rs['p99']['median'])}"
    )
    lines.append(
        "  servo-side compute p50 in the run [us]: "
        + ", ".join(f"{n} {_f(v['median'], '.0f')}" for n, v in rt_["servo_compute_p50_us"].items())
    )
    sp50 = r["servo_python_us_p50"]
    back, paced = sp50["in_process_per_node"], sp50.get("in_process_paced_per_node", {})
    lines.append(
        "  the same in one process, back to back / paced at the servo rate [us]: "
        + ", ".join(f"{n} {_f(back[n], '.0f')}/{_f(paced.get(n), '.0f')}" for n in SERVO_CHAIN)
    )
    wm = r["world_model"]
    lines += ["", "world-model terms, ns per call (median), nasrem / bare Pinocchio:"]
    for name, entry in wm["robots"].items():
        cells = ", ".join(f"{row['term']} {row['nasrem_ns']:.0f}/{row['bare_ns']:.0f}" for row in entry["rows"])
        lines.append(f"  {name} ({entry['dof']} DOF): {cells}")
    lines += ["", *format_viewer(r["viewer"])]
    if r.get("force"):
        lines += ["", *format_force(r["force"])]
    if r.get("adaptation"):
        lines += ["", *format_adaptation(r["adaptation"])]
    lines += ["", "goals:"]
    for gl in r["goals"]:
        state = "met " if gl["met"] else ("MISS" if gl["met"] is False else "n/a ")
        off = "" if gl["met"] or gl["off_by"] is None else f"  ({gl['off_by']:.2f}x off)"
        lines.append(f"  {state} {gl['figure']:<42} {_f(gl['value']):>10}  goal {gl['goal']:<8}{off}")
    return "\n".join(lines)
