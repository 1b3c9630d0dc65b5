"""The empty-label fill in the labelling pipeline: through_tracklets runs it by default, names it
in take_swaps, and --no-empty-fill (TrackletParams.empty_fill False) leaves the label empty."""

from dataclasses import replace

import numpy as np

from romo_blender.body.layouts import load_layout
from romo_blender.labelling.networks import label_capture, through_tracklets, tracklet_defaults
from romo_blender.synth.takes import generate_take


def rihand_held_null():
    """(layout, take, truth, RIHAND's index, a per-frame result): production seed 2006 with the other
    lab's failure made certain - RIHAND's points held null by the networks (its label backed at
    0.2 beside a 0.8 null) and no other point given that label."""
    layout = load_layout("production")
    take = generate_take(layout, n_frames=240, seed=2006, noise="production")
    truth = take.truth["point_marker"]
    result = label_capture(take.capture, layout, per_frame=True)
    j = layout.index("RIHAND")
    scores = result.scores.array()
    scores[..., j] = 0
    mine = truth == j
    scores[mine] = 0
    scores[mine, j], scores[mine, -1] = 0.2, 0.8
    return layout, take, truth, j, replace(result, scores=scores.astype(np.float16))


def test_a_marker_the_networks_leave_null_all_take_is_filled_by_default(label_models):
    layout, take, truth, j, result = rihand_held_null()
    mine = truth == j
    params = tracklet_defaults(layout)
    off = through_tracklets(take.capture, result, replace(params, empty_fill=False), layout=layout)
    assert not (off.labels == j).any() and not [s for s in off.take_swaps if s.kind == "filled"]
    on = through_tracklets(take.capture, result, params, layout=layout)
    fills = {s.a: s for s in on.take_swaps if s.kind == "filled"}
    assert "RIHAND" in fills  # (this take's LOHAND, left null by the networks in some frames, is filled too)
    got = on.labels == j
    assert (got & mine).sum() >= 0.9 * mine.sum() and not (got & ~mine).any()
    assert fills["RIHAND"].frames == int(got.sum())
    # only the filled labels' samples moved, each onto its own marker's points
    moved = on.labels != off.labels
    assert (off.labels[moved] == -1).all()
    assert np.isin(on.labels[moved], [layout.index(a) for a in fills]).all()
    assert (truth[moved] == on.labels[moved]).mean() > 0.95


def test_the_artists_fixes_bound_the_fill(label_models):
    layout, take, truth, j, result = rihand_held_null()
    mine = truth == j
    params = tracklet_defaults(layout)
    t, p = (int(x[0]) for x in np.nonzero(mine))
    # a RIHAND sample the artist made null stays null; the rest of its trajectory is filled
    on = through_tracklets(take.capture, result, params, fixes={(t, p): -1}, layout=layout)
    assert on.labels[t, p] == -1 and (on.labels == j).sum() >= 0.9 * mine.sum() - 1
    # a label the artist gave somewhere is theirs: never filled
    t2, p2 = (int(x[-1]) for x in np.nonzero(mine))
    on = through_tracklets(take.capture, result, params, fixes={(t2, p2): j}, layout=layout)
    assert not [s for s in on.take_swaps if s.kind == "filled" and s.a == "RIHAND"]
