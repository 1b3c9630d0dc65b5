"""Rigid check of labels: released off-distance labels, free labels taken by points that fit."""

import numpy as np
import pytest

from romo_blender.errors import RomoError
from romo_blender.tracking.rigid_check import RigidParams, rigid_pairs, label_positions, rigid_relabel

# Two rigid bodies of four markers (labels 0-3 and 4-7), 40 cm apart, each turning on its own.
BODY = np.array([[0, 0, 0], [0.06, 0, 0], [0, 0.08, 0], [0.02, 0.03, 0.07]], np.float32)


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float32)


def take(frames=200, seed=0, jitter=0.0005):
    """positions [T, 9, 3] (slot 8 a ghost drifting 20 cm off both bodies) and their true labels."""
    rng = np.random.default_rng(seed)
    pos = np.empty((frames, 9, 3), np.float32)
    for t in range(frames):
        for b, centre in enumerate(([0, 0, 1], [0.4, 0, 1])):
            pos[t, 4 * b:4 * b + 4] = BODY @ rot_z(0.02 * t * (b + 1)).T + centre + [0.001 * t, 0, 0]
    pos[:, 8] = [0.2, 0.2, 1.2]
    pos[:, 8, 0] += 0.002 * np.arange(frames)
    pos += rng.normal(0, jitter, pos.shape).astype(np.float32)
    truth = np.tile(np.r_[np.arange(8), -1], (frames, 1)).astype(np.int32)
    return pos, truth


def test_rigid_pairs_are_the_bodies_own():
    pos, truth = take()
    a, b, d, spread = rigid_pairs(label_positions(pos, truth, 8), RigidParams())
    assert len(a) == 2 * 6  # 6 pairs per body
    assert np.all(a // 4 == b // 4) and np.all(spread < 0.002)
    want = np.linalg.norm(BODY[a % 4] - BODY[b % 4], axis=1)
    np.testing.assert_allclose(d, want, atol=0.002)


def _pairs_by_nanmedian(X, params):
    """rigid_pairs without its distance prefilter: every pair's medians by np.nanmedian."""
    from romo_blender.tracking.rigid_check import _STAT_FRAMES, pair_distances
    T, N = X.shape[:2]
    S = X[np.unique(np.linspace(0, T - 1, min(T, _STAT_FRAMES)).astype(np.int64))]
    a, b = np.triu_indices(N, 1)
    d = pair_distances(S, a, b)
    enough = np.isfinite(d).sum(0) >= min(params.min_frames, len(S))
    a, b, d = a[enough], b[enough], d[:, enough]
    med = np.nanmedian(d, axis=0)
    spread = np.nanmedian(np.abs(d - med), axis=0)
    keep = (spread <= params.max_spread) & (med <= params.max_distance)
    return a[keep], b[keep], med[keep].astype(np.float32), spread[keep].astype(np.float32)


def test_distance_prefilter_keeps_every_pair_and_value():
    """The pairs whose lower half of distances lies beyond max_distance are dropped before the
    medians: the result is the plain medians' (pairs straddling the limit, gaps, a pair with
    exactly half its frames near)."""
    rng = np.random.default_rng(3)
    T, N = 300, 14
    X = rng.normal(0, 0.1, (1, N, 3)).astype(np.float32) + rng.normal(0, 0.001, (T, N, 3)).astype(np.float32)
    X[150:, 3] += 0.5  # label 3 moves off its partners for half the take
    X[rng.random((T, N)) < 0.15] = np.nan
    kept = []
    for max_distance in (0.1, 0.2, 0.35, 1.0):
        params = RigidParams(max_distance=max_distance, max_spread=0.3)
        got, want = rigid_pairs(X, params), _pairs_by_nanmedian(X, params)
        kept.append(len(want[0]))
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)
    assert kept[0] < kept[-1] and kept[0] > 0  # the limit dropped some pairs, not all


def test_swap_into_a_missing_label_and_a_null_point_are_mended():
    pos, truth = take()
    labels = truth.copy()
    # frames 50-89: label 1's point is called 2, label 2's point is left null
    labels[50:90, 1] = 2
    labels[50:90, 2] = -1
    # frames 120-129: label 5 missing, its point null
    labels[120:130, 5] = -1
    new, changed, cost = rigid_relabel(pos, labels, 8)
    np.testing.assert_array_equal(new, truth)
    assert changed.sum() == 40 * 2 + 10
    assert np.all(np.isfinite(cost[changed & (new >= 0)])) and np.nanmax(cost) < RigidParams().accept


def test_a_rare_label_gives_its_points_to_the_label_they_fit():
    # A label held in a few frames only (the absent upper-arm marker's label on the elbow's
    # point for a take's last frames) learned its pairs from those samples alone: its points
    # go to the label whose take-long pairs they fit, which is empty there.
    pos, truth = take()
    labels = truth.copy()
    labels[192:, 3] = 8  # 8 of 200 frames, label 8 is never held elsewhere
    new, changed, _ = rigid_relabel(pos, labels, 9)
    np.testing.assert_array_equal(new, truth)
    assert changed.sum() == 8


def test_ghost_near_nothing_stays_null_and_sound_labels_stay():
    pos, truth = take()
    labels = truth.copy()
    labels[10:20, 3] = -1  # a missing label with only the ghost and its own point open
    new, changed, _ = rigid_relabel(pos, labels, 8)
    assert np.all(new[:, 8] == -1)
    np.testing.assert_array_equal(new, truth)
    assert not changed[:10].any()


def test_locked_samples_are_never_moved():
    pos, truth = take()
    labels = truth.copy()
    labels[50:60, 1], labels[50:60, 2] = 2, -1
    locked = np.zeros(truth.shape, bool)
    locked[50:60, 1] = True  # the artist fixed the wrong label: it stays
    new, changed, _ = rigid_relabel(pos, labels, 8, locked=locked)
    np.testing.assert_array_equal(new[50:60, 1], 2)
    assert not changed[locked].any()


def test_absent_points_and_no_rigid_pairs():
    pos, truth = take(frames=30)
    pos[5, 0] = np.nan
    new, changed, _ = rigid_relabel(pos, truth, 8)
    assert new[5, 0] == -1 and not changed[np.isfinite(pos[..., 0])].any()
    loose = pos + np.random.default_rng(1).normal(0, 0.05, pos.shape).astype(np.float32)
    labels = truth.copy()
    labels[:, 2] = -1
    new, changed, _ = rigid_relabel(loose, labels, 8)
    np.testing.assert_array_equal(new, np.where(np.isfinite(loose[..., 0]), labels, -1))


@pytest.mark.parametrize("field, value", [("release", 0.0), ("accept", -1.0), ("max_spread", np.nan),
                                          ("min_partners", 0), ("passes", 0)])
def test_bad_parameters_are_named(field, value):
    pos, truth = take(frames=10)
    with pytest.raises(RomoError, match=field):
        rigid_relabel(pos, truth, 8, RigidParams(**{field: value}))


@pytest.mark.parametrize("frames", [1, 2])
def test_tiny_and_empty_takes(frames):
    pos, truth = take(frames=frames)
    new, changed, _ = rigid_relabel(pos, truth, 8)
    np.testing.assert_array_equal(new, truth)
    empty = np.full_like(pos, np.nan)
    new, changed, cost = rigid_relabel(empty, truth, 8)
    assert np.all(new == -1) and not np.isfinite(cost).any()


def test_pair_distances_are_numpys_norm_bit_for_bit():
    from romo_blender.tracking.rigid_check import pair_distances
    rng = np.random.default_rng(5)
    X = rng.normal(0, 1, (40, 9, 3)).astype(np.float32)
    X[rng.random((40, 9)) < 0.2] = np.nan
    a, b = np.triu_indices(9, 1)
    want = np.linalg.norm(X[:, a] - X[:, b], axis=2)
    got = pair_distances(X, a, b)
    assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True)


def test_halves_side_by_side_give_the_one_piece_labels(monkeypatch):
    """A pass's candidate pairs and frames are split in halves on two threads: the same labels,
    changes and costs as in one piece, with swaps, nulls, locks and a label rare over the
    whole take but common in one half (rarity is the take's, not a half's)."""
    import romo_blender.tracking.rigid_check as RC
    rng = np.random.default_rng(7)
    T, B = 1200, 9  # 36 labels: 630 pairs, past the pair split's threshold
    pos = np.empty((T, 4 * B + 1, 3), np.float32)
    for b in range(B):
        turn = np.stack([rot_z(0.01 * t * (b + 1)) for t in range(T)])
        pos[:, 4 * b:4 * b + 4] = np.einsum("kj,tij->tki", BODY, turn) + [0.3 * b, 0, 1]
    pos[:, -1] = [0.1, 0.25, 1.1]  # a ghost
    pos += rng.normal(0, 0.0005, pos.shape).astype(np.float32)
    lab = np.tile(np.r_[np.arange(4 * B), -1], (T, 1)).astype(np.int32)
    for t in rng.choice(T, 150, replace=False):  # swaps of two labels of one body, and nulls
        b = 4 * rng.integers(B)
        lab[t, [b, b + 1]] = lab[t, [b + 1, b]]
    lab[rng.random(lab.shape) < 0.02] = -1
    lab[:, 35] = -1
    lab[1100:1140, 35] = 35  # held in 3 % of the take: rare, though not in its last half
    locked = rng.random(lab.shape) < 0.02
    halves = rigid_relabel(pos, lab, 4 * B, locked=locked)
    monkeypatch.setattr(RC, "PASS_THREADS", 1)
    whole = rigid_relabel(pos, lab, 4 * B, locked=locked)
    for h, w in zip(halves, whole):
        np.testing.assert_array_equal(h, w)
    assert halves[1].sum() > 100  # the check had work to do
