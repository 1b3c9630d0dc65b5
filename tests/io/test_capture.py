import numpy as np
import pytest

from romo_blender.errors import RomoError
from romo_blender.io.capture import Capture, is_unlabelled
from romo_blender.io.take_cache import load_capture, save_capture


def small_capture():
    pos = np.arange(4 * 3 * 3, dtype=np.float32).reshape(4, 3, 3)
    pos[1, 2] = np.nan
    pos[3, 0, 1] = np.nan  # one NaN coordinate hides the whole sample
    return Capture(pos, ["A", "*1", ""], 120.0, subjects=["S", "", ""], name="t")


def test_visible_and_missing():
    cap = small_capture()
    assert cap.visible.tolist() == [[1, 1, 1], [1, 1, 0], [1, 1, 1], [0, 1, 1]]
    assert np.isnan(cap.positions[3, 0]).all()
    assert cap.missing_fraction() == pytest.approx(2 / 12)
    assert cap.duration_s == pytest.approx(4 / 120)


def test_frame_cloud_lists_visible_points_with_source_columns():
    cap = small_capture()
    cloud = cap.frame_cloud(1)
    assert cloud.indices.tolist() == [0, 1]
    np.testing.assert_array_equal(cloud.points, cap.positions[1, :2])
    with pytest.raises(RomoError, match="outside"):
        cap.frame_cloud(4)


def test_labels_and_subjects():
    cap = small_capture()
    assert cap.full_labels() == ["S:A", "*1", ""]
    assert [is_unlabelled(l) for l in cap.labels] == [False, True, True]


@pytest.mark.parametrize("kwargs, message", [
    (dict(positions=np.zeros((2, 3)), labels=[], frame_rate=1), "shape"),
    (dict(positions=np.zeros((2, 2, 3)), labels=["a"], frame_rate=1), "labels"),
    (dict(positions=np.zeros((2, 1, 3)), labels=["a"], frame_rate=0), "frame rate"),
    (dict(positions=np.zeros((2, 1, 3)), labels=["a"], frame_rate=float("nan")), "frame rate"),
    (dict(positions=np.zeros((2, 1, 3)), labels=["a"], frame_rate=1, residuals=np.zeros((3, 1))), "residuals"),
])
def test_bad_captures_are_refused(kwargs, message):
    with pytest.raises(RomoError, match=message):
        Capture(**kwargs)


def test_select_points():
    cap = small_capture().select_points([2, 0])
    assert cap.labels == ["", "A"] and cap.positions.shape == (4, 2, 3)


def test_select_frames_keeps_every_per_frame_array_and_the_frame_numbers():
    cap = small_capture()
    cap.residuals = np.arange(cap.positions[..., 0].size, dtype=np.float32).reshape(cap.positions.shape[:2])
    cap.filled = cap.residuals > 5
    part = cap.select_frames(1, 3)
    np.testing.assert_array_equal(part.positions, cap.positions[1:3])
    np.testing.assert_array_equal(part.residuals, cap.residuals[1:3])
    np.testing.assert_array_equal(part.filled, cap.filled[1:3])
    assert part.first_frame == cap.first_frame + 1 and part.labels == cap.labels


def test_cache_round_trip(tmp_path):
    cap = small_capture()
    back = load_capture(save_capture(cap, tmp_path / "c.npz"))
    np.testing.assert_array_equal(back.positions, cap.positions)
    assert back.labels == cap.labels and back.subjects == cap.subjects
    assert back.frame_rate == cap.frame_rate and back.source_axes == cap.source_axes


def test_cache_errors(tmp_path):
    with pytest.raises(RomoError, match="not found"):
        load_capture(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"junk")
    with pytest.raises(RomoError, match="unreadable"):
        load_capture(bad)


def test_duplicate_columns_found():
    from romo_blender.io.capture import Capture, duplicate_columns
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(50, 4, 3))
    pos[:, 3] = pos[:, 1]  # a marker exported twice
    pos[10:20, 3] = np.nan  # gaps do not count against it
    pos[:, 2] = pos[:, 0]
    pos[:30, 2] += 0.01  # together only for 40 % of the frames: not a double
    cap = Capture(positions=pos, labels=["A", "B", "*0", "*1"], frame_rate=100.0)
    assert duplicate_columns(cap) == [(3, 1, 1.0)]
