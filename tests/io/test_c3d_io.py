import glob
import os

import numpy as np
import pytest

from conftest import write_raw_c3d
from romo_blender.io.c3d_io import UNIT_SCALE, axes_matrix, read_c3d, read_raw, write_c3d
from romo_blender.io.capture import Capture
from romo_blender.errors import RomoError


def walk(frames=50, points=4, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.uniform(100, 1500, (1, points, 3))
    return base + rng.normal(0, 2, (frames, points, 3)).cumsum(axis=0)


@pytest.mark.parametrize("units, scale", [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0)])
def test_units_become_metres(tmp_path, units, scale):
    pts = walk()
    path = write_raw_c3d(tmp_path / "u.c3d", pts, ["A", "B", "C", "D"], units=units)
    cap = read_c3d(path)
    assert cap.source_units == units
    np.testing.assert_allclose(cap.positions, pts * scale, rtol=1e-5, atol=1e-6)


def test_y_up_lab_becomes_blender_z_up(tmp_path):
    pts = walk()
    path = write_raw_c3d(tmp_path / "y.c3d", pts, list("ABCD"), x_screen="+X", y_screen="+Y")
    cap = read_c3d(path)
    x, y, z = (pts * 1e-3).transpose(2, 0, 1)
    np.testing.assert_allclose(cap.positions[..., 0], x, rtol=1e-5)
    np.testing.assert_allclose(cap.positions[..., 1], -z, rtol=1e-5)  # right-handed
    np.testing.assert_allclose(cap.positions[..., 2], y, rtol=1e-5)


def test_axes_matrix_is_a_rotation():
    for xs, ys in [("+X", "+Z"), ("+X", "+Y"), ("-Y", "+Z"), ("+Z", "-X")]:
        m = axes_matrix(xs, ys)
        np.testing.assert_allclose(m @ m.T, np.eye(3))
        assert np.linalg.det(m) == pytest.approx(1.0)
    with pytest.raises(RomoError, match="same axis"):
        axes_matrix("+X", "-X")
    with pytest.raises(RomoError, match="unknown axis"):
        axes_matrix("+W", "+Z")


def test_negative_residual_and_zero_samples_are_missing(tmp_path):
    pts = walk()
    pts[5:9, 1] = np.nan  # written with residual -1
    pts[20, 2] = 0.0  # an old writer's gap
    cap = read_c3d(write_raw_c3d(tmp_path / "g.c3d", pts, list("ABCD")))
    assert not cap.visible[5:9, 1].any() and cap.visible[4, 1] and cap.visible[9, 1]
    assert not cap.visible[20, 2]
    assert np.isnan(cap.residuals[5, 1]) and cap.residuals[4, 1] >= 0


def test_model_outputs_dropped_labels_unique_subjects_split(tmp_path):
    labels = ["Male:LFHD", "Male:LFHD", "Female:LFHD", "LKneeAngles", "PELO", "*3"]
    pts = walk(points=len(labels))
    path = write_raw_c3d(tmp_path / "m.c3d", pts, labels, point_groups={"ANGLES": ["LKneeAngles"]})
    cap = read_c3d(path)
    assert cap.labels == ["LFHD", "LFHD.001", "LFHD", "*3"]
    assert cap.subjects == ["Male", "Male", "Female", ""]
    assert len(set(cap.full_labels())) == 4
    assert read_c3d(path, keep_model_outputs=True).n_points == 6


def test_plug_in_gait_outputs_dropped_props_kept(tmp_path):
    # Plug-in Gait writes its joint centres and static pelvis points as points; props are markers
    labels = ["LASI", "LHJC", "RKJC", "LWJC", "LPelvis", "Club1", "Ball1", "LKNE"]
    path = write_raw_c3d(tmp_path / "p.c3d", walk(points=len(labels)), labels)
    assert read_c3d(path).labels == ["LASI", "Club1", "Ball1", "LKNE"]


def test_write_then_read_round_trips(tmp_path):
    pts = walk(points=3)
    pts[10:15, 0] = np.nan
    src = write_raw_c3d(tmp_path / "src.c3d", pts, ["S:A", "B", "*2"], units="cm",
                        x_screen="+X", y_screen="+Y", rate=240.0)
    first = read_c3d(src)
    write_c3d(first, tmp_path / "out.c3d")
    second = read_c3d(tmp_path / "out.c3d")
    np.testing.assert_allclose(second.positions, first.positions, atol=1e-6, equal_nan=True)
    assert second.labels == first.labels and second.subjects == first.subjects
    assert second.frame_rate == 240.0 and second.source_units == "cm"
    assert second.source_axes == first.source_axes
    raw = read_raw(tmp_path / "out.c3d")
    assert np.isnan(raw.residuals[10:15, 0]).all()  # gaps are marked invalid in the file


def test_write_keeps_the_input_untouched(tmp_path):
    src = write_raw_c3d(tmp_path / "src.c3d", walk(), list("ABCD"))
    before = open(src, "rb").read()
    write_c3d(read_c3d(src), tmp_path / "copy.c3d")
    assert open(src, "rb").read() == before


def test_own_reader_matches_ezc3d_in_its_child_process(tmp_path):
    from romo_blender.io.c3d_native import read_in_child
    pts = walk(points=5)
    pts[3:7, 2] = np.nan
    path = str(write_raw_c3d(tmp_path / "n.c3d", pts, list("ABCDE"), x_screen="+Y", y_screen="+Z"))
    a, b = read_raw(path), read_in_child(path, "ezc3d")
    np.testing.assert_allclose(np.where(np.isnan(a.residuals)[..., None], 0, a.points),
                               np.where((b["residuals"] < 0)[..., None], 0, b["points"]), atol=1e-4)
    assert (np.isnan(a.residuals) == (b["residuals"] < 0)).all()
    assert a.labels == b["labels"] and a.rate == b["rate"] and a.x_screen == b["x_screen"]
    assert a.frames_declared == a.frames_read == len(pts)


@pytest.mark.parametrize("stored, unit", [("mm\x00\x00", "mm"), ("mete", "m"), ("millimeters", "mm"),
                                          (" cm ", "cm"), ("METRES", "m"), ("", "mm")])
def test_units_read_as_other_readers_read_them(tmp_path, stored, unit):
    path = write_raw_c3d(tmp_path / "u.c3d", walk(), list("ABCD"), units=stored or " ")
    cap = read_c3d(path)
    assert cap.source_units == unit
    np.testing.assert_allclose(cap.positions, walk().astype(np.float32) * UNIT_SCALE[unit], rtol=1e-5)


def test_unknown_units_name_the_value(tmp_path):
    with pytest.raises(RomoError, match="unknown POINT:UNITS 'parsec'"):
        read_c3d(write_raw_c3d(tmp_path / "u.c3d", walk(), list("ABCD"), units="parsec"))


@pytest.mark.shared
def test_real_takes(shared_data):
    cmu = read_c3d(os.path.join(shared_data, "c3d/real/cmu_85_02.c3d"))
    assert (cmu.n_frames, cmu.frame_rate, cmu.n_points) == (810, 120.0, 41)
    assert cmu.subjects[0] == "Male" and "LFHD" in cmu.labels
    head = cmu.positions[:, cmu.labels.index("LFHD"), 2]
    assert 1.4 < np.nanmedian(head) < 2.0  # metres, Z up
    hdm = read_c3d(os.path.join(shared_data, "c3d/real/hdm05_mm_01-02_03_120.c3d"))
    assert (hdm.n_frames, hdm.frame_rate, hdm.n_points) == (3990, 120.0, 44)
    assert hdm.labels[:3] == ["*0", "*1", "*2"]


@pytest.mark.shared
def test_every_vendor_file_reads_or_fails_clearly(shared_data):
    for path in sorted(glob.glob(os.path.join(shared_data, "c3d", "vendors", "*.c3d"))):
        try:
            cap = read_c3d(path)
        except RomoError as exc:
            msg = str(exc)
            assert msg.startswith(path) and "\n" not in msg and len(msg) < 300, msg
            continue
        assert cap.n_points > 0 and cap.frame_rate > 0 and cap.n_frames > 0
        finite = cap.positions[np.isfinite(cap.positions)]
        assert finite.size == 0 or np.abs(finite).max() < 100, path  # metres, not millimetres
