"""Flip repair: short implausible rotation spikes are replaced, real motion is kept."""

import numpy as np

from romo_blender.body.rotations import slerp
from romo_blender.solving.flip_repair import find_spikes, limit_turns, repair_spikes, unobserved_joints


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


def test_turns_of_unobserved_joints_are_limited_and_others_kept():
    T, rate = 120, 120.0
    base = np.linspace(0, 40, T)
    spiky = base.copy()
    spiky[60] += 45  # one frame 45 degrees off: 27 from a window median, so find_spikes keeps it
    q = np.stack([about_z(spiky), about_z(spiky)], 1)
    out = limit_turns(q, np.array([True, False]), rate)
    steps = angle_deg(out[1:], out[:-1]) * rate
    assert steps[:, 0].max() <= 2400 and angle_deg(out[:, 0], about_z(base)).max() < 1.0
    np.testing.assert_allclose(angle_deg(out[:, 1], q[:, 1]), 0, atol=1e-6)  # observed joint untouched
    slow = about_z(np.linspace(0, 90, T))[:, None]
    np.testing.assert_allclose(angle_deg(limit_turns(slow, np.array([True]), rate), slow), 0, atol=1e-6)


def test_unobserved_joints_have_no_marker_on_or_below_them():
    parents = np.array([-1, 0, 1, 0, 3])  # 0 - 1 - 2 and 0 - 3 - 4
    assert unobserved_joints(parents, [2]).tolist() == [False, False, False, True, True]
    assert unobserved_joints(parents, [1, 3]).tolist() == [False, False, True, False, True]


def _spikes_from_whole_take_medians(q, rate):
    """find_spikes as defined: every frame's window median read, then the runs of far frames
    that hold a fast step (the reference for the medians read only around fast frames)."""
    from romo_blender.body.rotations import continuous_quaternions, median_rotations, unit
    from romo_blender.solving import flip_repair as fr
    window = max(3, int(round(fr.WINDOW_S * rate)) | 1)
    q = continuous_quaternions(unit(q))
    far = angle_deg(q, median_rotations(q, window)) > fr.MAX_DEVIATION_DEG
    turn = np.zeros(far.shape)
    turn[1:] = angle_deg(q[1:], q[:-1]) * rate
    fast = (turn > fr.MAX_TURN_DEG_S) | (np.concatenate([turn[1:], np.zeros((1,) + turn.shape[1:])]) > fr.MAX_TURN_DEG_S)
    out = np.zeros_like(far)
    for j in range(far.shape[1]):
        t = 0
        while t < len(far):
            if far[t, j]:
                e = t
                while e + 1 < len(far) and far[e + 1, j]:
                    e += 1
                out[t:e + 1, j] = fast[t:e + 1, j].any()
                t = e + 1
            else:
                t += 1
    return out


def test_spikes_match_the_whole_take_medians_on_random_takes():
    from romo_blender.body.rotations import matrix_to_quaternion, rotvec_to_matrix
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(60):
        T, J = int(rng.integers(30, 500)), 4
        rv = np.cumsum(rng.normal(0, 0.02, (T, J, 3)), 0)
        for _ in range(int(rng.integers(0, 6))):  # flips of 1-80 frames, some longer than a window
            a, n, j = int(rng.integers(0, T)), int(rng.integers(1, 80)), int(rng.integers(0, J))
            rv[a:a + n, j] += rng.normal(0, 1.5, 3)
        q = matrix_to_quaternion(rotvec_to_matrix(rv))
        ref = _spikes_from_whole_take_medians(q, 120.0)
        found += ref.any()
        assert np.array_equal(find_spikes(q, 120.0), ref)
    assert found > 20
