"""Tracklet clustering and labelling on synthetic takes (no bpy, no shared data)."""

import numpy as np
import pytest

from romo_blender.dev.benchmarks.tracklets import label_confidences, marker_take
from romo_blender.errors import RomoError
from romo_blender.tracking.graph import greedy_matching, pairs_within, pos_radius, sortable_key
from romo_blender.tracking.tracklets import FIX_NONE, TrackletParams, build_tracklets, fixes_array, label_tracklets


def f1(pred, truth, visible):
    """Labelling F1: a prediction counts when non-null; a hit when it equals the truth."""
    hit = ((pred == truth) & (pred >= 0) & visible).sum()
    precision = hit / max(1, ((pred >= 0) & visible).sum())
    recall = hit / max(1, (truth >= 0).sum())
    return 2 * precision * recall / max(1e-12, precision + recall)


def per_frame_labels(conf):
    n = conf.shape[2] - 1
    am = np.where(np.isnan(conf[..., 0]), n, np.nan_to_num(conf, nan=-1).argmax(axis=2))
    return np.where(am == n, -1, am)


def purity(ids, truth):
    """Tracklets whose samples carry more than one true identity (ghost = -1 counts)."""
    vis = ids >= 0
    pairs = np.unique(np.stack([ids[vis], truth[vis]], axis=1), axis=0)
    return int((np.bincount(pairs[:, 0]) > 1).sum())


@pytest.fixture(scope="module")
def noisy():
    return marker_take(frames=1200, markers=60, seed=3, ghosts=2.0, gaps_per_s=0.1, error_rate=0.2)


@pytest.fixture(scope="module")
def noisy_result(noisy):
    return label_tracklets(noisy.positions, noisy.features, noisy.confidences, noisy.frame_rate)


def test_pairs_within_matches_brute_force():
    rng = np.random.default_rng(0)
    frame = np.sort(rng.integers(0, 30, 600)).astype(np.int32)
    pos = rng.uniform(-0.2, 0.2, (600, 3)).astype(np.float32)
    for gap in (1, 3):
        i, j, d = pairs_within(frame, pos, frame, pos, gap, 0.06, table_size=7 * 64)
        got = set(zip(i.tolist(), j.tolist()))
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        want = set(zip(*np.nonzero((frame[None, :] == frame[:, None] + gap) & (dist <= 0.06))))
        assert got == want and len(i) == len(got)
        assert np.allclose(d, dist[i, j], atol=1e-6)


def test_greedy_matching_equals_sequential_greedy():
    rng = np.random.default_rng(1)
    left = rng.integers(0, 300, 3000)
    right = rng.integers(0, 200, 3000)
    w = rng.random(3000).astype(np.float32)
    w[::7] = 0.5  # ties resolve by edge index
    key = sortable_key(w)
    got = greedy_matching(left, right, key, 300, 200)
    want = np.zeros(3000, bool)
    used_l, used_r = set(), set()
    for e in np.argsort(key):
        if left[e] not in used_l and right[e] not in used_r:
            want[e] = True
            used_l.add(left[e])
            used_r.add(right[e])
    assert np.array_equal(got, want)


def test_sortable_key_orders_negative_weights():
    w = np.array([0.5, -2.0, 0.0, -0.1, 3.0], np.float32)
    assert np.array_equal(np.argsort(sortable_key(w)), np.argsort(w))


def test_k_partite_constraints(noisy, noisy_result):
    _, ids, conf = noisy_result
    visible = ~np.isnan(noisy.positions[..., 0])
    assert np.array_equal(ids >= 0, visible)  # every point in exactly one tracklet
    t = np.nonzero(visible)[0]
    per_frame = np.unique(np.stack([t, ids[visible]], axis=1), axis=0)
    assert len(per_frame) == visible.sum()  # no tracklet holds two points of one frame
    assert np.isnan(conf[~visible]).all() and (conf[visible] >= 0).all() and (conf[visible] <= 1 + 1e-6).all()


def test_clean_take_gives_one_tracklet_per_trajectory():
    take = marker_take(frames=900, markers=70, seed=4, ghosts=0, gaps_per_s=0, with_confidences=False)
    # Short occlusions (within a 4-frame window) are bridged.
    for m, t0 in ((3, 100), (17, 400), (40, 401), (60, 700)):
        take.positions[t0:t0 + 2][take.truth[t0:t0 + 2] == m] = np.nan
    trk = build_tracklets(take.positions, take.features, take.frame_rate, TrackletParams(window=4))
    assert trk.count == 70 and purity(trk.ids(), take.truth) == 0


def test_clean_slow_take_positions_only():
    # Positions alone separate markers while each moves less per frame than
    # half its spacing: true at 480 Hz for hands moving at up to ~3 m/s, 1.5 cm apart.
    take = marker_take(frames=1200, markers=70, frame_rate=480.0, seed=4, ghosts=0, gaps_per_s=0,
                       with_confidences=False, feature_dim=None)
    trk = build_tracklets(take.positions, None, take.frame_rate)
    assert trk.count == 70 and purity(trk.ids(), take.truth) == 0


def test_tracklet_voting_beats_per_frame(noisy, noisy_result):
    labels, ids, _ = noisy_result
    visible = ~np.isnan(noisy.positions[..., 0])
    per_frame = f1(per_frame_labels(noisy.confidences), noisy.truth, visible)
    tracklet = f1(labels, noisy.truth, visible)
    assert per_frame < 0.85
    assert tracklet > 0.99 and tracklet > per_frame
    assert purity(ids, noisy.truth) <= 0.02 * (ids.max() + 1)


def test_each_label_once_per_frame(noisy_result):
    labels = noisy_result[0]
    t = np.nonzero(labels >= 0)[0]
    key = t * (labels.max() + 1) + labels[labels >= 0]
    assert np.bincount(key).max() == 1


def test_features_beat_positions_only(noisy, noisy_result):
    visible = ~np.isnan(noisy.positions[..., 0])
    labels, _, _ = label_tracklets(noisy.positions, None, noisy.confidences, noisy.frame_rate)
    positions_only = f1(labels, noisy.truth, visible)
    assert f1(per_frame_labels(noisy.confidences), noisy.truth, visible) < positions_only
    assert positions_only < f1(noisy_result[0], noisy.truth, visible)


def _take_without(take, marker):
    """The take with one marker removed, and its confidences regenerated from the truth."""
    pos = take.positions.copy()
    truth = take.truth.copy()
    gone = truth == marker
    pos[gone] = np.nan
    truth[gone] = -1
    return pos, truth


def test_swap_inside_trajectory_is_split():
    take = marker_take(frames=600, markers=40, seed=5, ghosts=0.5, gaps_per_s=0, with_confidences=False)
    a, b, t0 = 7, 12, 300
    pos, truth = _take_without(take, b)
    # Marker a's path carries label b from t0 on: one continuous trajectory, two labels.
    late = np.zeros_like(truth, bool)
    late[t0:] = True
    truth[late & (truth == a)] = b
    conf = label_confidences(truth, 40, 0.1, np.random.default_rng(0))
    labels, ids, _ = label_tracklets(pos, take.features, conf, take.frame_rate)
    early_ids = np.unique(ids[:t0][truth[:t0] == a])
    late_ids = np.unique(ids[t0:][truth[t0:] == b])
    assert set(early_ids.tolist()).isdisjoint(late_ids.tolist())
    assert (labels[:t0][truth[:t0] == a] == a).all()
    assert (labels[t0:][truth[t0:] == b] == b).all()


def test_fixes_propagate_to_tracklets():
    take = marker_take(frames=400, markers=40, seed=6, ghosts=0.5, gaps_per_s=0, with_confidences=False)
    a, z = 5, 20
    pos, truth = _take_without(take, z)
    # The network consistently calls marker a "z": only a fix can tell.
    called = np.where(truth == a, z, truth)
    conf = label_confidences(called, 40, 0.1, np.random.default_rng(1))
    is_a = truth == a
    slot = int(np.nonzero(is_a[50])[0][0])
    base, _, _ = label_tracklets(pos, take.features, conf, take.frame_rate)
    assert (base[is_a] == z).mean() > 0.99

    fixed, _, fconf = label_tracklets(pos, take.features, conf, take.frame_rate, fixes={(50, slot): a})
    assert (fixed[is_a] == a).all()
    assert fconf[50, slot] == 1.0
    assert (fixed[~is_a] == base[~is_a]).mean() > 0.999  # the rest is untouched

    nulled, _, _ = label_tracklets(pos, take.features, conf, take.frame_rate, fixes={(50, slot): -1})
    assert (nulled[is_a] == -1).all()

    # Two different fixes on one tracklet cut it between them.
    arr = np.full(pos.shape[:2], FIX_NONE)
    arr[50, slot] = a
    late = int(np.nonzero(is_a[350])[0][0])
    arr[350, late] = 30
    two, ids, _ = label_tracklets(pos, take.features, conf, take.frame_rate, fixes=arr)
    assert two[50, slot] == a and two[350, late] == 30
    assert ids[50, slot] != ids[350, late]
    assert (two[:51][is_a[:51]] == a).all() and (two[350:][is_a[350:]] == 30).all()


def test_fix_validation():
    with pytest.raises(RomoError):
        fixes_array({(0, 0): 9}, (2, 2), 5)
    assert fixes_array(None, (2, 2), 5).min() == FIX_NONE


def test_q0_votes_and_q1_sums():
    # One marker, 40 frames: label 0 wins most frames narrowly, label 1 some strongly.
    T = 40
    pos = np.zeros((T, 1, 3), np.float32)
    pos[:, 0, 0] = np.arange(T) * 0.005
    weak = np.array([0.40, 0.35, 0.05, 0.20], np.float32)
    strong = np.array([0.02, 0.95, 0.01, 0.02], np.float32)
    conf = np.where((np.arange(T) % 5 < 3)[:, None, None], weak, strong).astype(np.float32)
    vote, _, vconf = label_tracklets(pos, None, conf, 120.0, TrackletParams(q=0))
    summed, _, _ = label_tracklets(pos, None, conf, 120.0, TrackletParams(q=1))
    squared, _, _ = label_tracklets(pos, None, conf, 120.0, TrackletParams(q=2))
    assert (vote == 0).all() and np.allclose(vconf, 24 / 40)
    assert (summed == 1).all() and (squared == 1).all()


def test_conflicting_tracklets_share_a_label_per_frame():
    # Two parallel markers both called label 0; the stronger keeps it, the other takes its runner-up.
    T = 60
    pos = np.zeros((T, 2, 3), np.float32)
    pos[:, :, 0] = np.arange(T)[:, None] * 0.004
    pos[:, 1, 1] = 0.2
    conf = np.zeros((T, 2, 4), np.float32)
    conf[:, 0] = [0.9, 0.05, 0.0, 0.05]
    conf[:, 1] = [0.6, 0.3, 0.0, 0.1]
    labels, ids, _ = label_tracklets(pos, None, conf, 120.0)
    assert (labels[:, 0] == 0).all() and (labels[:, 1] == 1).all()


@pytest.mark.parametrize("rate", [60.0, 240.0])
def test_other_frame_rates(rate):
    take = marker_take(frames=int(rate * 5), markers=50, frame_rate=rate, seed=7, ghosts=0,
                       gaps_per_s=0, with_confidences=False)
    trk = build_tracklets(take.positions, take.features, rate)
    assert trk.count == 50 and purity(trk.ids(), take.truth) == 0


def test_radius_scales_with_rate_and_gap():
    assert pos_radius(0.05, 120, 1) == pytest.approx(0.05)
    assert pos_radius(0.05, 60, 1) == pytest.approx(0.10)
    assert pos_radius(0.05, 240, 2) == pytest.approx(0.05)
    assert TrackletParams().frames(4, 240) == 8 and TrackletParams().frames(4, 60) == 2


def test_bad_inputs():
    with pytest.raises(RomoError):
        build_tracklets(np.zeros((3, 2, 2)), None, 120.0)
    with pytest.raises(RomoError):
        build_tracklets(np.zeros((3, 2, 3)), None, 120.0, TrackletParams(window=0))
    empty = np.full((5, 3, 3), np.nan, np.float32)
    labels, ids, conf = label_tracklets(empty, None, np.zeros((5, 3, 4), np.float32), 120.0)
    assert (labels == -1).all() and (ids == -1).all() and np.isnan(conf).all()


def test_chain_ids_across_blocks():
    from romo_blender.tracking.graph import chain_ids
    # Two interleaved chains and a singleton, resolved with tiny blocks.
    pred = np.array([-1, -1, 0, 1, -1, 2, 3, 5, 6], np.int32)
    for block in (2, 3, 100):
        tid, order, starts = chain_ids(pred, block=block)
        assert tid.tolist() == [0, 1, 0, 1, 2, 0, 1, 0, 1]
        assert order.tolist() == [0, 2, 5, 7, 1, 3, 6, 8, 4] and starts.tolist() == [0, 4, 8, 9]


def test_non_finite_confidences_and_outside_fixes_are_refused():
    pos = np.zeros((4, 1, 3), np.float32)
    conf = np.full((4, 1, 3), 0.5, np.float32)
    with pytest.raises(RomoError):
        label_tracklets(pos, None, conf, 120.0, fixes={(9, 0): 1})
    conf[2, 0, 1] = np.nan
    with pytest.raises(RomoError):
        label_tracklets(pos, None, conf, 120.0)


def test_error_bursts_are_not_split():
    # A network error burst (A W A) or a null run inside one trajectory keeps it whole.
    take = marker_take(frames=400, markers=30, seed=8, ghosts=0, gaps_per_s=0, with_confidences=False)
    called = take.truth.copy()
    is_a = take.truth == 4
    burst = np.zeros_like(is_a)
    burst[100:140] = True
    called[burst & is_a] = 9  # marker 9 is present too: a conflict the tracklet must win
    called[(np.arange(400) >= 250)[:, None] & (np.arange(400) < 280)[:, None] & is_a] = -1
    conf = label_confidences(called, 30, 0.1, np.random.default_rng(2))
    labels, ids, _ = label_tracklets(take.positions, take.features, conf, take.frame_rate)
    assert len(np.unique(ids[is_a])) == 1
    assert (labels[is_a] == 4).all() and (labels[take.truth == 9] == 9).all()


def test_label_predecessors_skip_labels_held_twice():
    from romo_blender.tracking.graph import flatten_nodes, label_predecessors
    nodes = flatten_nodes(np.zeros((4, 3, 3), np.float32))
    labels = np.array([0, 1, 2, 1, 0, -1, 2, 2, 0, 0, 1, 2])
    assert label_predecessors(nodes, labels).tolist() == [-1, -1, -1, 1, 0, -1, -1, -1, 4, 8, -1, -1]


def test_fast_neighbours_keep_their_labels_with_motion():
    """Two markers 5 cm apart speeding up to 9 cm per frame (a hand at take-off): nearest-
    point linking swaps them once a step exceeds half their spacing; velocities from the
    per-frame labels keep them apart, and keep the tracklets whole."""
    T = 40
    step = np.minimum(0.01 + 0.004 * np.arange(T), 0.09)
    x = np.concatenate([[0.0], np.cumsum(step[1:])]).astype(np.float32)
    pos = np.zeros((T, 2, 3), np.float32)
    pos[:, 0, 0], pos[:, 1, 0] = x, x + 0.05
    conf = np.full((T, 2, 3), 0.01, np.float32)
    conf[:, 0, 0] = conf[:, 1, 1] = 0.98
    conf[30] = [[0.4, 0.5, 0.1], [0.5, 0.4, 0.1]]  # one frame the networks swap: tracklets fix it
    got = {m: label_tracklets(pos, None, conf, 120.0, TrackletParams(motion=m)) for m in (False, True)}
    truth = np.tile(np.array([0, 1]), (T, 1))
    assert (got[True][0] == truth).all() and len(np.unique(got[True][1])) == 2
    assert len(np.unique(got[False][1])) > 2  # plain linking breaks (and swaps) them


def test_motion_prediction_helps_positions_only():
    take = marker_take(frames=1200, markers=60, seed=5, ghosts=1.0, gaps_per_s=0.05, error_rate=0.2)
    visible = ~np.isnan(take.positions[..., 0])
    got = [f1(label_tracklets(take.positions, None, take.confidences, take.frame_rate,
                              TrackletParams(motion=m))[0], take.truth, visible) for m in (False, True)]
    assert got[1] > got[0]


def test_float16_inputs_match_float32(noisy, noisy_result):
    labels, ids, _ = label_tracklets(noisy.positions, noisy.features.astype(np.float16),
                                     noisy.confidences.astype(np.float16), noisy.frame_rate)
    assert (labels == noisy_result[0]).mean() > 0.999 and (ids == noisy_result[1]).mean() > 0.99


def test_bench_tracklets_runs_small():
    from romo_blender.dev.benchmarks.tracklets import bench_tracklets
    out = bench_tracklets(frames=300, points=40)
    assert out["tracklet_s"] > 0 and out["peak_mb"] > 0 and out["label_accuracy"] > 0.99


def test_edge_threads_change_nothing(monkeypatch):
    """Edge building on two threads (graph.THREADS) gives the same tracklets as on one."""
    from romo_blender.tracking import graph
    take = marker_take(600, 40, seed=3, feature_dim=16, with_confidences=False)
    got = []
    for threads in (1, 2):
        monkeypatch.setattr(graph, "THREADS", threads)
        trk = build_tracklets(take.positions, take.features, take.frame_rate, TrackletParams(motion=False))
        got.append((trk.order, trk.starts))
    assert all(np.array_equal(a, b) for a, b in zip(*got))


def test_bench_tracklet_rows_against_the_path_before():
    import argparse
    from romo_blender.dev.benchmarks.tracklets import run
    report = {}
    run(report, argparse.Namespace(tracklet_frames=300, repeats=1))
    assert report["tracklet_s"] > 0 and report["tracklet_before_s"] > 0 and report["tracklet_speedup"] > 0
    if report["tracklet_stage_peak_mb"] is not None:  # Linux: the stage's own peak
        assert report["tracklet_stage_peak_mb"] >= report["tracklet_stage_extra_mb"] >= 0
    assert report["tracklet_alone_s"] > 0  # the same take's stage in a process of its own


def test_cli_arguments_round_trip():
    import argparse
    from romo_blender.tracking.tracklets import add_tracklet_arguments, tracklet_params_from_args
    parser = argparse.ArgumentParser()
    add_tracklet_arguments(parser)
    assert tracklet_params_from_args(parser.parse_args([])) == TrackletParams()
    got = tracklet_params_from_args(parser.parse_args(["--lambda-fet", "0", "--q", "0", "--no-motion"]))
    assert got.lambda_fet == 0 and got.q == 0 and not got.motion
    assert tracklet_params_from_args(parser.parse_args(["--motion"]), TrackletParams(motion=False)).motion
    got = tracklet_params_from_args(parser.parse_args(["--no-rigid", "--rigid-accept", "0.006"]))
    assert not got.rigid and got.rigid_accept == 0.006 and got.rigid_release == TrackletParams().rigid_release
    with pytest.raises(RomoError):
        tracklet_params_from_args(parser.parse_args(["--window", "0"]))
    with pytest.raises(RomoError, match="release"):
        tracklet_params_from_args(parser.parse_args(["--rigid-release", "-0.01"]))
    # flags left out come from the layout's defaults, given ones win
    base = TrackletParams(th_fet=0.5, window=2)
    got = tracklet_params_from_args(parser.parse_args(["--window", "6"]), base)
    assert got.th_fet == 0.5 and got.window == 6 and got.lambda_fet == base.lambda_fet


def test_layout_tracklet_defaults_file(tmp_path):
    import json
    from romo_blender.labelling.networks import tracklet_defaults
    assert tracklet_defaults("production", str(tmp_path)) == TrackletParams()  # no file: the class defaults
    path = tmp_path / "cmu41_tracklets.json"
    path.write_text(json.dumps({"layout": "cmu41", "params": {"th_fet": 0.5, "lambda_fet": 0.1}}))
    got = tracklet_defaults("cmu41", str(tmp_path))
    assert got.th_fet == 0.5 and got.lambda_fet == 0.1 and got.window == TrackletParams().window
    for bad in ({"params": {"th_fett": 0.5}}, {"params": {"window": 0}}, {"no": 1}):
        path.write_text(json.dumps(bad))
        with pytest.raises(RomoError):
            tracklet_defaults("cmu41", str(tmp_path))
    path.write_text("{not json")
    with pytest.raises(RomoError, match="bad tracklet defaults"):
        tracklet_defaults("cmu41", str(tmp_path))


def test_sweep_writes_the_best_point_as_defaults(tmp_path):
    from types import SimpleNamespace
    from romo_blender.dev.evaluation.sweep import GRID, write_defaults
    from romo_blender.labelling.networks import tracklet_defaults
    args = SimpleNamespace(models=str(tmp_path), noise="grab", seeds="2000-2001", frames=100, acro=0.2, **GRID)
    best = {"lambda_fet": 0.4, "th_pos": 0.08, "th_fet": 1.0, "q": 1.0, "window": 4, "rigid_release": 0.01,
            "rigid_accept": 0.004, "objective": 99.0}
    write_defaults("cmu41", args, best, None)
    got = tracklet_defaults("cmu41", str(tmp_path))
    assert (got.lambda_fet, got.th_fet) == (0.4, 1.0)



def test_more_candidates_than_labels():
    pos = np.zeros((10, 2, 3), np.float32)
    pos[:, 1, 1] = 0.5
    conf = np.tile(np.array([0.8, 0.12, 0.08], np.float32), (10, 2, 1))
    labels, _, _ = label_tracklets(pos, None, conf, 120.0, TrackletParams(candidates=9))
    assert sorted(labels[0].tolist()) == [0, 1]


def test_rigid_check_only_where_asked():
    """With the rigid check off, the tracklet labels are the network's; on, a point that fits
    a missing label's rigid partners takes it (a marker cluster turning as one)."""
    rng = np.random.default_rng(4)
    T, n = 120, 5
    shape = rng.uniform(-0.05, 0.05, (n, 3)).astype(np.float32)
    ang = np.linspace(0, 2, T)
    rot = np.stack([np.cos(ang), -np.sin(ang), 0 * ang, np.sin(ang), np.cos(ang), 0 * ang,
                    0 * ang, 0 * ang, 1 + 0 * ang], 1).reshape(T, 3, 3).astype(np.float32)
    pos = np.einsum("tij,pj->tpi", rot, shape) + np.array([0, 0, 1], np.float32)
    conf = np.zeros((T, n, n + 1), np.float32)
    conf[:, np.arange(n), np.arange(n)] = 0.9
    conf[..., n] = 0.1
    conf[:, 4] = 0
    conf[:, 4, n] = 1.0  # the network leaves marker 4 null throughout
    # its partner distances come from frames where it was labelled: the first 40, then
    # it is hidden for 10 frames (a new tracklet after), where the network drops it
    conf[:40, 4, 4], conf[:40, 4, n] = 0.9, 0.1
    pos[40:50, 4] = np.nan
    off, _, _ = label_tracklets(pos, None, conf, 120.0, TrackletParams(rigid=False))
    assert np.all(off[:40, 4] == 4) and np.all(off[40:, 4] == -1)
    on, _, tconf = label_tracklets(pos, None, conf, 120.0)
    assert np.all(on[50:] == np.arange(n)) and np.all(on[:40] == np.arange(n))
    assert np.all(tconf[50:, 4] >= 0.5)


def test_node_argmax_of_float16_rows_is_the_float_argmax():
    from romo_blender.tracking.votes import node_argmax
    rng = np.random.default_rng(2)
    conf = rng.random((500, 9)).astype(np.float16)
    conf[:40] = 0  # ties: the first wins
    conf[40:60, 3] = conf[40:60, 5] = 1
    flat = rng.permutation(500)[:300]
    want = conf[flat].astype(np.float32).argmax(1)
    assert np.array_equal(node_argmax(conf, flat), want)
    conf[7, :4] = -0.0  # a sign bit: the float order, not the bits'
    conf[9, 2] = -0.5
    assert np.array_equal(node_argmax(conf, flat), conf[flat].astype(np.float32).argmax(1))
    assert np.array_equal(node_argmax(conf.astype(np.float32), flat), conf[flat].astype(np.float32).argmax(1))
