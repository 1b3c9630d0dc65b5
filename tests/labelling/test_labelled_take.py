import numpy as np
import pytest

from romo_blender.errors import RomoError
from romo_blender.io.capture import Capture
from romo_blender.labelling.labelled_take import assemble


def raw_take():
    pos = np.arange(3 * 3 * 3, dtype=np.float32).reshape(3, 3, 3)
    pos[2, 1] = np.nan
    return Capture(pos, ["*0", "*1", "*2"], 100.0, name="t")


def test_assemble_puts_points_in_layout_order_and_keeps_nulls():
    raw = raw_take()
    # frame 0: p0->B, p1->A, p2 null; frame 1: swap; frame 2: p1 missing
    labels = np.array([[1, 0, -1], [0, 1, -1], [1, 0, -1]])
    conf = np.full((3, 3), 0.9, np.float32)
    take = assemble(raw, labels, ["A", "B"], conf)
    m = take.markers
    assert m.labels == ["A", "B"] and m.n_frames == 3
    np.testing.assert_array_equal(m.positions[0, 0], raw.positions[0, 1])
    np.testing.assert_array_equal(m.positions[1, 0], raw.positions[1, 0])
    assert np.isnan(m.positions[2, 0]).all()  # its point was missing
    assert take.source_column.tolist() == [[1, 0], [0, 1], [-1, 0]]
    assert np.isnan(take.confidence[2, 0]) and take.confidence[0, 0] == pytest.approx(0.9)
    assert take.unlabelled.n_points == 1 and take.unlabelled.visible.all()


def test_assemble_refuses_double_use_and_bad_shapes():
    raw = raw_take()
    with pytest.raises(RomoError, match="two points"):
        assemble(raw, np.array([[0, 0, -1]] * 3), ["A", "B"])
    with pytest.raises(RomoError, match="shape"):
        assemble(raw, np.zeros((2, 3), int), ["A", "B"])
    with pytest.raises(RomoError, match="outside"):
        assemble(raw, np.full((3, 3), 5), ["A", "B"])
