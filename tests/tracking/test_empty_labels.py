"""Empty labels filled: an unlabelled trajectory that keeps an empty body label's distances to its
segment partners, and that the networks back, takes the label; without that backing, where the
label is carried, fixed by the artist, or the samples were made null, nothing changes."""

import copy

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.synth.takes import generate_take
from romo_blender.tracking import empty_labels
from romo_blender.tracking.absent_labels import ranges_for
from romo_blender.tracking.empty_labels import find_empty_fills


@pytest.fixture(scope="module")
def take():
    layout = load_layout("production")
    t = generate_take(layout, n_frames=240, seed=2006, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    labels = np.where(truth >= 0, truth, -1)
    # one tracklet per marker, one per ghost column (as a clean clustering would give)
    cols = np.broadcast_to(np.arange(truth.shape[1]), truth.shape)
    ids = np.where(truth >= 0, truth, 1000 + cols)
    ids = np.where(np.isfinite(t.capture.positions).all(2), ids, -1)
    return layout, t.capture, labels, ids


def scores_for(layout, labels, backed: dict):
    """Per-frame scores [T, P, M+1]: 0.9 for each sample's own label (null for -1), and
    ``backed`` {point label: (other label, probability)} beside it."""
    T, P = labels.shape
    s = np.zeros((T, P, layout.n_markers + 1), np.float32)
    r, c = np.nonzero(np.ones((T, P), bool))
    s[r, c, np.where(labels >= 0, labels, layout.n_markers).ravel()] = 0.9
    for j, (a, p) in backed.items():
        s[labels == j, a] = p
    return s


def run(layout, capture, labels, ids, scores, **kw):
    return find_empty_fills(capture.positions, labels, ids, scores, ranges_for(layout), capture.frame_rate,
                            layout.names, **kw)


def test_a_hand_marker_left_null_all_take_gets_its_label_back(take):
    layout, capture, truth, ids = take
    j = layout.index("RIHAND")
    nulled = np.where(truth == j, -1, truth)
    scores = scores_for(layout, truth, {j: (j, 0.2)})  # the networks back RIHAND weakly, null wins
    out, fills = run(layout, capture, nulled, ids, scores)
    present = truth == j
    assert present.any(1).mean() > 0.5
    np.testing.assert_array_equal(out, truth)  # every RIHAND sample back, nothing else touched
    assert [(f.a, f.kind, f.frames) for f in fills] == [("RIHAND", "filled", int(present.sum()))]
    assert "RIHAND" in fills[0].message() and f"{fills[0].frames} frames" in fills[0].message()


def test_without_the_networks_backing_or_where_carried_nothing_moves(take):
    layout, capture, truth, ids = take
    j = layout.index("RIHAND")
    nulled = np.where(truth == j, -1, truth)
    weak = scores_for(layout, truth, {j: (j, empty_labels.MIN_SUPPORT / 2)})
    out, fills = run(layout, capture, nulled, ids, weak)
    assert fills == [] and np.array_equal(out, nulled)
    # the label carried by another point in most frames: not empty, not filled
    k = layout.index("RTHM3")
    stolen = np.where(truth == k, j, nulled)
    out, fills = run(layout, capture, stolen, ids, scores_for(layout, truth, {j: (j, 0.3)}))
    assert fills == [] and np.array_equal(out, stolen)
    # a full take: nothing to do
    out, fills = run(layout, capture, truth, ids, scores_for(layout, truth, {}))
    assert fills == [] and out is truth


def test_what_the_artist_fixed_stays(take):
    layout, capture, truth, ids = take
    j = layout.index("RIHAND")
    nulled = np.where(truth == j, -1, truth)
    scores = scores_for(layout, truth, {j: (j, 0.3)})
    locked = np.zeros(layout.n_markers, bool)
    locked[j] = True
    assert run(layout, capture, nulled, ids, scores, locked=locked)[1] == []
    out, fills = run(layout, capture, nulled, ids, scores, keep_null=truth == j)
    assert fills == [] and np.array_equal(out, nulled)


def test_a_point_beside_a_wrong_partner_label_is_not_filled(take):
    # a ghost riding 7 cm from the right hand marker keeps RIHAND's distance to ROHAND,
    # but no network calls it RIHAND: it stays a ghost
    layout, capture, truth, ids = take
    j, o = layout.index("RIHAND"), layout.index("ROHAND")
    pos = np.asarray(capture.positions).copy()
    oh = np.nanmean(np.where((truth == o)[..., None], pos, np.nan), axis=1)  # [T, 3] ROHAND per frame
    ghost = oh + np.array([0.07, 0.0, 0.0], np.float32)
    pos = np.concatenate([np.where((truth == j)[..., None], np.nan, pos), ghost[:, None]], 1)
    labels = np.concatenate([np.where(truth == j, -1, truth), np.full((len(pos), 1), -1)], 1)
    ids2 = np.concatenate([np.where(truth == j, -1, ids), np.full((len(pos), 1), 5000)], 1)
    ids2[~np.isfinite(pos).all(2)] = -1
    scores = scores_for(layout, labels, {})
    out, fills = find_empty_fills(pos, labels, ids2, scores, ranges_for(layout), capture.frame_rate, layout.names)
    assert fills == [] and np.array_equal(out, labels)
    # the same ghost backed by the networks would be taken: the backing is what decides
    scores[:, -1, j] = 0.3
    out, fills = find_empty_fills(pos, labels, ids2, scores, ranges_for(layout), capture.frame_rate, layout.names)
    assert [f.a for f in fills] == ["RIHAND"] and (out[:, -1] == j).mean() > 0.5


def test_a_hand_marker_the_segmentation_put_in_the_hand_is_backed_by_the_hand_null(take):
    # the hand network scored it (finger columns only): 0 for every body label, null high
    from romo_blender.labelling.networks import wrist_hands
    layout, capture, truth, ids = take
    j = layout.index("RIHAND")
    nulled = np.where(truth == j, -1, truth)
    scores = scores_for(layout, nulled, {})  # RIHAND's points: null 0.9, RIHAND 0
    parts = np.where(truth == j, 2, 0).astype(np.int8)
    hands = wrist_hands(layout)
    assert hands[j] == 2 and hands[layout.index("LOHAND")] == 1 and hands[layout.index("RFWT")] == 0
    assert run(layout, capture, nulled, ids, scores)[1] == []  # no segmentation given: not backed
    out, fills = run(layout, capture, nulled, ids, scores, parts=parts, hand_of=hands)
    np.testing.assert_array_equal(out, truth)
    assert [f.a for f in fills] == ["RIHAND"]
    # in the other hand, or with the hand network calling it a finger marker: not backed
    assert run(layout, capture, nulled, ids, scores, parts=np.where(parts == 2, 1, 0), hand_of=hands)[1] == []
    fingery = scores.copy()
    fingery[truth == j, -1] = 0.2
    assert run(layout, capture, nulled, ids, fingery, parts=parts, hand_of=hands)[1] == []
    # a label that does not ride the wrist gets no such backing from a hand-segmented run
    k = layout.index("RFWT")
    no_waist = np.where(truth == k, -1, truth)
    waist_scores = scores_for(layout, no_waist, {})
    assert run(layout, capture, no_waist, ids, waist_scores, parts=np.where(truth == k, 2, 0), hand_of=hands)[1] == []


def contest(layout, capture, labels, ids, scores, **kw):
    from romo_blender.tracking.contested_labels import find_contested
    return find_contested(capture.positions, labels, ids, scores, ranges_for(layout), capture.frame_rate, layout, **kw)


def test_a_label_held_off_its_segment_goes_to_the_trajectory_on_it(take):
    # the hand's RIHAND point holds RIWR (a forearm marker) while RIWR's own point is unlabelled:
    # as the wrist bends the holder's distances to the forearm's markers change, the run's do not
    layout, capture, truth, ids = take
    w, h = layout.index("RIWR"), layout.index("RIHAND")
    wrong = np.where(truth == w, -1, np.where(truth == h, w, truth))
    scores = scores_for(layout, wrong, {-1: (w, 0.3)})  # the networks back RIWR for the unlabelled points
    out, moved = contest(layout, capture, wrong, ids, scores)
    assert [(m.a, m.kind) for m in moved] == [("RIWR", "contested")]
    assert np.array_equal(out == w, truth == w)  # every RIWR sample back on its own point
    assert not (out[truth == h] >= 0).any()  # the holder unlabelled there (the fill's to judge)
    assert "RIWR" in moved[0].message() and f"{moved[0].frames} frames" in moved[0].message()
    # the artist's label stays, and so do samples the artist made null
    locked = np.zeros(layout.n_markers, bool)
    locked[w] = True
    assert contest(layout, capture, wrong, ids, scores, locked=locked)[1] == []
    assert contest(layout, capture, wrong, ids, scores, keep_null=truth == w)[1] == []
    # without the networks' backing nothing moves
    assert contest(layout, capture, wrong, ids, scores_for(layout, wrong, {}))[1] == []


def test_a_label_with_one_partner_is_contested_only_away_from_the_wrists(take):
    # LTHI has one partner on the thigh (LKNE): the ankle marker's point holds LTHI while LTHI's own
    # point is unlabelled; as the knee bends the holder's distance to LKNE changes, the run's does not
    from romo_blender.labelling.networks import wrist_hands
    layout, capture, truth, ids = take
    hands = wrist_hands(layout)
    t, k = layout.index("LTHI"), layout.index("LANK")
    wrong = np.where(truth == t, -1, np.where(truth == k, t, truth))
    scores = scores_for(layout, wrong, {-1: (t, 0.3)})
    out, moved = contest(layout, capture, wrong, ids, scores, hand_of=hands)
    assert [(m.a, m.kind) for m in moved] == [("LTHI", "contested")]
    assert np.array_equal(out == t, truth == t)
    # without knowing the wrists, two partners are asked of every label, as before
    assert contest(layout, capture, wrong, ids, scores)[1] == []
    # a wrist's label with one partner left (RMID0 hidden) is not contested: a prop's reflection
    # rides the hand as rigidly as its marker
    o, f = layout.index("ROHAND"), layout.index("RIWR")
    hidden = copy.copy(capture)
    hidden.positions = np.where((truth == layout.index("RMID0"))[..., None], np.nan, capture.positions)
    wrong = np.where(truth == o, -1, np.where(truth == f, o, truth))
    wrong = np.where(truth == layout.index("RMID0"), -1, wrong)
    assert contest(layout, hidden, wrong, ids, scores_for(layout, wrong, {-1: (o, 0.3)}), hand_of=hands)[1] == []


def test_true_labels_and_a_frozen_take_are_left_alone(take):
    layout, capture, truth, ids = take
    scores = scores_for(layout, truth, {-1: (layout.index("RIWR"), 0.3)})
    out, moved = contest(layout, capture, truth, ids, scores)  # ghosts unlabelled, every holder true
    assert moved == [] and out is truth
    # the same swap in a take where nothing moves: the two are alike, the labels stay
    w, h = layout.index("RIWR"), layout.index("RIHAND")
    frozen = copy.copy(capture)
    frozen.positions = np.repeat(np.asarray(capture.positions)[:1], len(capture.positions), axis=0)
    keep = np.repeat(truth[:1], len(truth), axis=0)
    wrong = np.where(keep == w, -1, np.where(keep == h, w, keep))
    ids0 = np.repeat(ids[:1], len(ids), axis=0)
    assert contest(layout, frozen, wrong, ids0, scores_for(layout, wrong, {-1: (w, 0.3)}))[1] == []


def test_many_fills_make_one_report_line():
    from romo_blender.tracking.take_check import TakeSwap, check_messages
    fills = [TakeSwap(n, "", -0.001, 1, "filled", f) for n, f in (("C7", 63), ("CLAV", 170), ("LKNE", 11))]
    swap = TakeSwap("LTHI", "LKNE", -0.9, 30)
    lines = check_messages([swap] + fills)
    assert [k for k, _ in lines] == ["swap", "filled"]
    assert "3 labels" in lines[1][1] and "C7 63, CLAV 170, LKNE 11" in lines[1][1]
    assert check_messages(fills[:1]) == [("filled", fills[0].message())]
