"""Flip repair: short implausible rotation spikes are replaced, real motion is kept."""

import numpy as np

from romo_blender.flip_repair import find_spikes, repair_spikes, slerp


def about_z(deg):
    h = np.radians(np.asarray(deg, float)) / 2
    return np.stack([np.cos(h), np.zeros_like(h), np.zeros_like(h), np.sin(h)], -1)


def angle_deg(a, b):
    return np.degrees(2 * np.arccos(np.abs(np.sum(a * b, -1)).clip(0, 1)))


def test_a_flip_is_found_and_bridged():
    T = 240
    truth = about_z(np.linspace(0, 60, T))[:, None]  # one joint turning slowly
    q = truth.copy()
    q[100:106, 0] = about_z(np.linspace(0, 60, T)[100:106] + 170)  # a 6-frame twist flip
    bad = find_spikes(q, 120.0)
    assert bad[100:106, 0].all() and bad.sum() == 6
    fixed = repair_spikes(q, bad)
    assert angle_deg(fixed, truth).max() < 0.01


def test_fast_ramps_and_quick_waves_are_kept():
    T, rate = 240, 120.0
    t = np.arange(T) / rate
    ramp = np.clip((t - 0.8) / 0.1, 0, 1) * 150  # 150 degrees in 0.1 s: 1500 deg/s, a fast kick
    wave = 35 * np.exp(-((t - 1.2) / 0.03) ** 2)  # out and back in ~0.1 s
    q = np.stack([about_z(ramp), about_z(wave)], 1)
    assert not find_spikes(q, rate).any()


def test_slerp_ends_and_midpoint():
    a, b = about_z(0.0), about_z(90.0)
    np.testing.assert_allclose(slerp(a, b, np.array(0.0)), a, atol=1e-12)
    np.testing.assert_allclose(slerp(a, -b, np.array(1.0)), b, atol=1e-12)  # either sign of b
    np.testing.assert_allclose(angle_deg(slerp(a, b, np.array(0.5)), about_z(45.0)), 0, atol=1e-6)
