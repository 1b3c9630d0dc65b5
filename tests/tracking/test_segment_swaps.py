"""The segment check: two neighbours on adjacent segments (the elbow's upper-arm and forearm
markers) labelled the other way round for the whole take are exchanged back, by which segment
each one moves with; true labels, a joint that never bends and the artist's labels stay."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.synth.takes import generate_take
from romo_blender.tracking.segment_swaps import candidate_pairs, find_segment_swaps
from romo_blender.tracking.take_check import apply_permutation, check_messages


def truth_take(layout, seed, frames=300):
    t = generate_take(layout, n_frames=frames, seed=seed, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    return np.where(np.isfinite(t.capture.positions), t.capture.positions, np.nan), np.where(truth >= 0, truth, -1)


def exchanged(layout, labels, a, b):
    ia, ib = layout.index(a), layout.index(b)
    out = labels.copy()
    out[labels == ia], out[labels == ib] = ib, ia
    return out


@pytest.fixture(scope="module")
def production():
    return load_layout("production")


def test_candidates_are_neighbours_on_a_parent_and_child_segment(production):
    names = {(production.names[a], production.names[b]) for a, b in candidate_pairs(production)}
    assert {("LELB", "LBEL"), ("RELB", "RBEL"), ("LKNE", "LKNU"), ("LIWR", "LIHAND")} <= names
    assert ("LELB", "LUPA") not in names and ("LUPA", "LELB") not in names  # one segment: no bend between
    assert ("LFHD", "RFHD") not in names


def test_an_elbow_pair_swapped_for_the_whole_take_is_exchanged_back(production):
    restored = 0
    for seed in (7230, 7231, 7232, 7233):
        pos, labels = truth_take(production, seed)
        assert find_segment_swaps(pos, labels, production)[1] == []  # true labels stay
        bad = exchanged(production, labels, "LELB", "LBEL")
        perm, swaps = find_segment_swaps(pos, bad, production)
        if swaps:
            assert [(s.a, s.b, s.kind) for s in swaps] == [("LELB", "LBEL", "segment")]
            np.testing.assert_array_equal(apply_permutation(bad, perm), labels)
            (kind, text), = check_messages(swaps)
            assert kind == "segment" and text.startswith("LELB and LBEL move with each other's segment")
            restored += 1
    assert restored >= 3
    locked = np.zeros(production.n_markers, bool)
    locked[production.index("LBEL")] = True  # the artist's label: left as the artist has it
    assert find_segment_swaps(pos, bad, production, locked)[1] == []


def test_a_joint_that_never_bends_decides_nothing(production):
    pos, labels = truth_take(production, 7230)
    frozen = np.repeat(pos[:1], len(pos), 0) + np.random.default_rng(0).normal(0, 4e-4, pos.shape)
    frozen_labels = np.repeat(labels[:1], len(pos), 0)
    bad = exchanged(production, frozen_labels, "LELB", "LBEL")
    assert find_segment_swaps(frozen.astype(np.float32), bad, production)[1] == []


def test_a_limb_marker_swapped_with_its_counterpart_goes_back_but_a_two_marker_segment_is_not_asked(production):
    # a shank marker labelled as the other leg's for the whole take: each moves with the other
    # leg's markers; a thigh has only LTHI and LKNE, which cannot say which of the two crossed over
    names = {(production.names[a], production.names[b]) for a, b in candidate_pairs(production)}
    assert ("LSHN", "RSHN") in names and ("LUPA", "RUPA") in names
    assert ("LTHI", "RTHI") not in names and ("LIHAND", "RIHAND") not in names
    pos, labels = truth_take(production, 7231)
    bad = exchanged(production, labels, "LSHN", "RSHN")
    perm, swaps = find_segment_swaps(pos, bad, production)
    assert [(s.a, s.b) for s in swaps] == [("LSHN", "RSHN")]
    np.testing.assert_array_equal(apply_permutation(bad, perm), labels)


def test_the_take_check_leaves_a_pair_whose_labels_move_with_their_own_segments(production):
    # the evidence the take check's veto reads: true labels say "as given", an injected swap does
    # not; a pair marked so is never swapped by the take check
    from romo_blender.tracking.segment_swaps import contradicted_swaps
    from romo_blender.tracking.take_check import find_take_swaps, template_for
    pos, labels = truth_take(production, 7230)
    pairs = [(production.index("LANK"), production.index("RANK")), (production.index("LFWT"), production.index("RFWT"))]
    assert contradicted_swaps(pos, labels, production, pairs).tolist() == [True, False]  # the waist: one segment
    bad = exchanged(production, labels, "LANK", "RANK")
    assert not contradicted_swaps(pos, bad, production, pairs[:1])[0]
    template = template_for(production)
    assert ("LANK", "RANK") in [(s.a, s.b) for s in find_take_swaps(pos, bad, template)[1]]
    kept = np.zeros(len(template.swap_pairs), bool)
    kept[template.swap_pairs.index(pairs[0])] = True
    assert ("LANK", "RANK") not in [(s.a, s.b) for s in find_take_swaps(pos, bad, template, kept=kept)[1]]
