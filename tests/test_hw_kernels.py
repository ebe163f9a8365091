"""The simulated arm's compiled kernels against the numpy calls they replaced: equal to the bit."""

from __future__ import annotations

import numpy as np

from nasrem.hw.kernels import clip_command, sense_joints

N = 6
LIMITS = np.array([100.0, 80.0, 60.0, 30.0, 20.0, 10.0])


def test_the_clip_is_numpys_minimum_and_maximum_and_says_when_it_changed_the_command() -> None:
    rng = np.random.default_rng(1)
    applied = np.zeros(N)
    changed_seen = set()
    for i in range(500):
        tau = rng.normal(scale=(1.0, 40.0)[i % 2], size=N)
        if i % 25 == 3:
            tau[i % N] = np.nan
        if i % 25 == 4:
            tau[i % N] = LIMITS[i % N]  # at the limit exactly: unchanged
        changed = clip_command(tau, LIMITS, -LIMITS, applied)
        want = np.maximum(np.minimum(tau, LIMITS), -LIMITS)
        np.testing.assert_array_equal(applied, want)
        assert changed == bool((want != tau).any())
        changed_seen.add(changed)
    assert changed_seen == {True, False}


def test_the_joint_readings_are_the_numpy_formulas() -> None:
    rng = np.random.default_rng(2)
    cpr = np.array([62.6, -107.8, 53.7, 76.0, 71.9, 76.7]) * 65536 / (2 * np.pi)
    counts, qd_meas, tau_meas, wrench = np.zeros(N, np.int64), np.zeros(N), np.zeros(N), np.zeros(6)
    for i in range(300):
        q, qvel, force = rng.uniform(-3, 3, N), rng.normal(size=N), rng.normal(size=N)
        f3, m3 = rng.normal(size=3), rng.normal(size=3)
        noise = rng.standard_normal(2 * N + 6)
        noisy = i % 3 != 0
        sense_joints(q, cpr, counts, qvel, force, noisy, noise, 0.01, 0.2, qd_meas, tau_meas, f3, m3, wrench)
        np.testing.assert_array_equal(counts, np.rint(q * cpr).astype(np.int64))
        if noisy:
            np.testing.assert_array_equal(qd_meas, qvel + noise[:N] * 0.01)
            np.testing.assert_array_equal(tau_meas, force + noise[N : 2 * N] * 0.2)
        else:
            np.testing.assert_array_equal(qd_meas, qvel)
            np.testing.assert_array_equal(tau_meas, force)
        np.testing.assert_array_equal(wrench, np.concatenate([f3, m3]))
    # Half-way counts round to even, as numpy's rint.
    half = np.array([0.5, 1.5, 2.5, -0.5, -1.5, 3.5]) / cpr
    sense_joints(half, cpr, counts, qvel, force, False, noise, 0.0, 0.0, qd_meas, tau_meas, f3, m3, wrench)
    np.testing.assert_array_equal(counts, np.rint(half * cpr).astype(np.int64))
