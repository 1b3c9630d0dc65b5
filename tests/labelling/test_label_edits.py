import numpy as np
import pytest

from romo_blender.errors import RomoError
from romo_blender.labelling.label_edits import (assign, column_of, label_stats, new_fixes, next_problem, span, swap,
                                                visible_run)
from romo_blender.tracking.tracklets import FIX_NONE


def setup():
    # 6 frames, 3 raw columns; column 2 is missing at frame 3
    visible = np.ones((6, 3), bool)
    visible[3, 2] = False
    labels = np.tile(np.array([0, 1, -1]), (6, 1))
    labels[3, 2] = -1
    return labels, new_fixes(labels.shape), visible


def test_swap_from_a_frame_on():
    labels, fixes, vis = setup()
    lab, fx = swap(labels, fixes, vis, 0, 1, from_frame=2)
    assert lab[:2].tolist() == [[0, 1, -1]] * 2
    assert lab[2:].tolist() == [[1, 0, -1]] * 4
    assert (fx[2:, :2] == [[1, 0]]).all() and (fx[:2] == FIX_NONE).all()
    assert labels[5, 0] == 0  # inputs are not modified
    with pytest.raises(RomoError, match="two different"):
        swap(labels, fixes, vis, 0, 0, 1)


def test_assign_takes_the_label_from_its_holder():
    labels, fixes, vis = setup()
    lab, fx = assign(labels, fixes, vis, column=2, label=0, frames=span(vis, 4, 2, "FORWARD"))
    assert lab[4:, 2].tolist() == [0, 0] and lab[4:, 0].tolist() == [-1, -1]
    assert lab[:4, 0].tolist() == [0] * 4  # before the current frame: unchanged
    assert fx[4, 0] == -1 and fx[4, 2] == 0
    # unlabel backward
    lab2, _ = assign(lab, fx, vis, column=1, label=-1, frames=span(vis, 2, 1, "BACKWARD"))
    assert lab2[:3, 1].tolist() == [-1] * 3 and lab2[3:, 1].tolist() == [1] * 3


def test_spans_follow_visibility_or_tracklets():
    _, _, vis = setup()
    assert visible_run(vis, 1, 2).tolist() == [True, True, True, False, False, False]
    assert span(vis, 4, 2, "WHOLE").tolist() == [False] * 4 + [True] * 2
    ids = np.zeros((6, 3), int)
    ids[3, 2] = -1  # no tracklet where the point is missing
    assert span(vis, 4, 2, "WHOLE", ids).tolist() == [True, True, True, False, True, True]
    with pytest.raises(RomoError, match="mode"):
        span(vis, 0, 0, "SIDEWAYS")


def test_stats_and_next_problem():
    labels, _, vis = setup()
    labels[2, 1] = -1  # marker 1 lost at frame 2
    conf = np.full(labels.shape, 0.9)
    conf[4, 0] = 0.1
    stats = label_stats(labels, conf, ["A", "B"])
    assert stats[0].present_percent == 100.0 and stats[1].present_percent == pytest.approx(500 / 6)
    assert stats[0].problem_frames.tolist() == [4] and stats[1].problem_frames.tolist() == [2]
    assert next_problem(stats[0], 0) == 4 and next_problem(stats[0], 4) == 4  # wraps round
    assert column_of(labels, 0, 1) == 1 and column_of(labels, 2, 1) == -1
