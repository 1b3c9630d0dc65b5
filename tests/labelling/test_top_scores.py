"""TopScores: a take's probabilities kept as each point's most probable labels and its null."""

import numpy as np
import pytest

from romo_blender.labelling.half import to_float16
from romo_blender.labelling.top_scores import TopScores
from romo_blender.tracking.votes import probabilities


def _rows(n, N, rng):
    z = rng.standard_normal((n, N + 1)) * 4
    p = np.exp(z - z.max(1, keepdims=True))
    return (p / p.sum(1, keepdims=True)).astype(np.float32)


def test_kept_rows_read_back_as_stored():
    rng = np.random.default_rng(0)
    T, P, N = 5, 7, 30
    sc = TopScores.empty(T, P, N, k=4)
    rows = _rows(T * P, N, rng)
    t, p = np.divmod(np.arange(T * P), P)
    sc.put(t, p, rows)
    dense = sc.array()
    half = to_float16(rows).astype(np.float32).reshape(T, P, N + 1)
    top = np.argsort(-half[..., :-1], axis=2)[..., :4]
    kept = np.zeros((T, P, N), bool)
    np.put_along_axis(kept, top, True, 2)
    np.testing.assert_array_equal(dense[..., :-1], np.where(kept, half[..., :-1], 0))  # the 4 largest, as float16
    np.testing.assert_array_equal(dense[..., -1], half[..., -1])  # null always
    assert sc.shape == (T, P, N + 1) and sc.nbytes < half.astype(np.float16).nbytes / 3
    # lookups agree with the dense rows, a label not kept reads 0
    col = rng.integers(0, N + 1, (T, P))
    want = np.take_along_axis(dense, col[..., None], 2)[..., 0]
    np.testing.assert_array_equal(sc.at(np.arange(T)[:, None], np.arange(P)[None], col), want)
    np.testing.assert_array_equal(probabilities(dense, np.arange(T)[:, None], np.arange(P)[None], col), want)
    np.testing.assert_array_equal(sc.dense(np.array([3, 1])), dense[[3, 1]])
    np.testing.assert_array_equal(sc.reshape(T * P, N + 1).take(np.array([8, 0])), dense.reshape(T * P, -1)[[8, 0]])


def test_kept_labels_are_those_of_the_values_argpartition():
    # the top k picked on the float16 bits: the same columns as on the float32 values, ties
    # (equal float16s, zeros, a -0) and tiny subnormal probabilities included
    rng = np.random.default_rng(1)
    rows = _rows(4000, 40, rng)
    rows[:500, 5:20] = 0.0
    rows[500:600, 3:9] = rows[500:600, 3:4]  # six-way ties at the boundary
    rows[600:700, 2] = -0.0
    rows[700:800] *= 1e-4  # mostly subnormal in float16
    sc = TopScores.empty(1, len(rows), 40, k=8)
    sc.put(np.zeros(len(rows), int), np.arange(len(rows)), rows)
    labels = to_float16(rows)[:, :-1].astype(np.float32)
    want = np.argpartition(-labels, 7, axis=1)[:, :8]
    np.testing.assert_array_equal(sc.index[0], want)


def test_absent_samples_and_bounds():
    sc = TopScores.empty(2, 3, 5)  # fewer labels than TOP_K: every label kept
    assert sc.index.shape[2] == 5 and not sc.array().any()
    with pytest.raises(ValueError):
        TopScores.empty(2, 3, 300)
    with pytest.raises(ValueError):
        sc.reshape(5, 6)


def test_tracklets_read_top_scores_as_their_dense_rows(label_models):
    """label_tracklets given a take's TopScores labels as it does given their dense rows."""
    from romo_blender.body.layouts import load_layout
    from romo_blender.labelling.networks import label_capture, tracklet_defaults
    from romo_blender.synth.takes import generate_take
    from romo_blender.tracking.tracklets import label_tracklets
    layout = load_layout("production")
    raw = generate_take(layout, n_frames=120, seed=7, noise="production").capture
    r = label_capture(raw, layout, per_frame=True)
    assert isinstance(r.scores, TopScores)
    pos = raw.positions.astype(np.float32)
    a = label_tracklets(pos, r.features, r.scores, raw.frame_rate, tracklet_defaults(layout))
    b = label_tracklets(pos, r.features, r.scores.array().astype(np.float16), raw.frame_rate, tracklet_defaults(layout))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
