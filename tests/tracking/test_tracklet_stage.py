"""The tracklet stage's fast path (issue 21: adjacent frames matched chunk by chunk with
feature distances read only where they can change the result, label velocities in spans,
the per-frame argmax on two threads) gives the same tracklets as the path before
(dev/benchmarks/tracklet_baseline.py), bit for bit."""

import numpy as np
import pytest

from romo_blender.dev.benchmarks.tracklet_baseline import previous_tracklets
from romo_blender.dev.benchmarks.tracklets import label_confidences, marker_take
from romo_blender.tracking import graph, votes
from romo_blender.tracking.graph import flatten_nodes
from romo_blender.tracking.tracklets import TrackletParams, build_tracklets, per_frame_labels


def _tracklets(take, conf, params):
    nodes = flatten_nodes(take.positions)
    labels = None
    if conf is not None and params.motion:
        labels = per_frame_labels(take.positions, conf.reshape(-1, conf.shape[2]), nodes=nodes)
    trk = build_tracklets(take.positions, take.features, take.frame_rate, params, labels, nodes)
    return trk.order, trk.starts


def _both_paths(take, conf, params):
    today = _tracklets(take, conf, params)
    with previous_tracklets():
        before = _tracklets(take, conf, params)
    return today, before


@pytest.mark.parametrize("seed, lambda_fet, motion, dtype", [
    (0, 0.2, True, np.float16), (1, 0.4, True, np.float16), (2, 0.2, False, np.float32),
    (3, 1.0, True, np.float32), (4, 0.0, True, np.float16)])
def test_fast_path_gives_the_same_tracklets(monkeypatch, seed, lambda_fet, motion, dtype):
    # small chunks and spans, so a short take crosses many of them, on two threads
    monkeypatch.setattr(graph, "ADJACENT_TABLE", 1 << 13)
    monkeypatch.setattr(graph, "_VELOCITY_SPAN", 1 << 10)
    take = marker_take(900, 60, seed=seed, feature_dim=16, with_confidences=False, feature_dtype=dtype)
    conf = label_confidences(take.truth, 60, 0.15, np.random.default_rng(seed), np.float16)
    params = TrackletParams(lambda_fet=lambda_fet, motion=motion)
    (order, starts), (order0, starts0) = _both_paths(take, conf, params)
    assert len(starts) > 60  # a real clustering, not everything in one or none
    assert np.array_equal(order, order0) and np.array_equal(starts, starts0)


def test_features_that_decide_between_close_points(monkeypatch):
    """Noisy features that no threshold drops, weighted heavily, on a fast-moving take:
    the greedy's choices between close points hang on the feature distances, which the
    fast path reads only where a rival edge could beat the lightest one."""
    monkeypatch.setattr(graph, "ADJACENT_TABLE", 1 << 13)
    take = marker_take(600, 60, seed=8, feature_dim=8, feature_noise=3.0, jitter=0.01,
                       with_confidences=False)
    conf = label_confidences(take.truth, 60, 0.3, np.random.default_rng(8), np.float16)
    for params in (TrackletParams(lambda_fet=2.0, th_fet=2.0, th_pos=0.15),
                   TrackletParams(lambda_fet=0.5, th_fet=0.8, motion=False)):
        (order, starts), (order0, starts0) = _both_paths(take, conf, params)
        assert np.array_equal(order, order0) and np.array_equal(starts, starts0)


def test_exact_ties_are_broken_as_before(monkeypatch):
    """Points copied onto others (a file that exports a marker twice) tie exactly in
    position and features: the same copy wins as before."""
    monkeypatch.setattr(graph, "ADJACENT_TABLE", 1 << 13)
    take = marker_take(600, 40, seed=5, feature_dim=16, with_confidences=False)
    pos, feat = take.positions.copy(), take.features.copy()
    pos[:, -6:], feat[:, -6:] = pos[:, :6], feat[:, :6]  # six markers exported twice
    take.positions, take.features = pos, feat
    conf = label_confidences(take.truth, 40, 0.1, np.random.default_rng(5), np.float16)
    (order, starts), (order0, starts0) = _both_paths(take, conf, TrackletParams())
    assert np.array_equal(order, order0) and np.array_equal(starts, starts0)


def test_velocity_spans_and_threads_change_nothing(monkeypatch):
    take = marker_take(700, 50, seed=6, feature_dim=8, with_confidences=False)
    conf = label_confidences(take.truth, 50, 0.2, np.random.default_rng(6), np.float16)
    nodes = flatten_nodes(take.positions)
    labels = per_frame_labels(take.positions, conf.reshape(-1, conf.shape[2]), nodes=nodes).reshape(-1)[nodes.flat]
    with previous_tracklets():
        before = graph.label_velocities(nodes, labels, take.frame_rate)
    assert np.abs(before).sum() > 0
    for span, threads in ((1 << 9, 2), (1 << 9, 1), (1 << 20, 2)):
        monkeypatch.setattr(graph, "_VELOCITY_SPAN", span)
        monkeypatch.setattr(graph, "ADJACENT_THREADS", threads)
        assert np.array_equal(graph.label_velocities(nodes, labels, take.frame_rate), before)


def test_argmax_threads_change_nothing(monkeypatch):
    rng = np.random.default_rng(7)
    conf = rng.random((50000, 12)).astype(np.float16)
    conf[::7, 3] = -0.0  # a sign bit: the float path
    flat = np.sort(rng.choice(len(conf), 40000, replace=False))
    got = []
    for threads in (1, 2):
        monkeypatch.setattr(votes, "ARGMAX_THREADS", threads)
        got.append(votes.node_argmax(conf, flat))
    assert np.array_equal(*got) and np.array_equal(got[0], conf[flat].astype(np.float32).argmax(1))


def test_median_threads_change_nothing(monkeypatch):
    from romo_blender.tracking import rigid_check
    rng = np.random.default_rng(9)
    d = rng.random((400, 333)).astype(np.float32)
    d[rng.random(d.shape) < 0.1] = np.nan
    d[:, 5] = np.nan  # a column with no finite value
    got = []
    for threads in (1, 2):
        monkeypatch.setattr(rigid_check, "MEDIAN_THREADS", threads)
        got.append(rigid_check._column_medians(d))
    assert np.array_equal(*got, equal_nan=True)
    assert np.isnan(got[0][5]) and np.allclose(got[0][:5], np.nanmedian(d[:, :5], axis=0))


def test_medians_by_partition_equal_the_sorted_ones():
    """rigid_check._medians (np.partition at the columns' middle indices) returns the values
    a full sort gives, for columns of every count of finite values (0, 1, 2, odd, even)."""
    from romo_blender.dev.benchmarks.label_baselines import _sorted_medians
    from romo_blender.tracking import rigid_check
    rng = np.random.default_rng(4)
    d = rng.random((301, 120)).astype(np.float32)
    for j in range(d.shape[1]):  # column j keeps j * 2.5 finite values, at random rows
        d[rng.permutation(301)[int(j * 2.5):], j] = np.nan
    d[::2, 7] = 0.25  # ties
    want = _sorted_medians(d)  # the full sort rigid_check used before
    assert np.array_equal(rigid_check._medians(d), want, equal_nan=True)
    assert np.isnan(want[0]) and np.isfinite(want[1:]).all()
