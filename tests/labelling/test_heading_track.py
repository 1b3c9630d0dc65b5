"""Temporal check of the alignment: short jumps are found, real turns are not."""

import os

import numpy as np
import pytest

from romo_blender.constants import REPO_ROOT
from romo_blender.labelling.heading_track import alignment_outliers

SAMPLE = os.path.join(REPO_ROOT, "samples", "sample_production.c3d")


def yaw(deg):
    a = np.radians(np.asarray(deg, float))
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a), 1
    return R


def test_a_short_jump_is_found_and_its_median_is_the_neighbours():
    deg = np.linspace(0, 30, 240)
    deg[100:108] += 90  # the alignment 90 degrees off for 8 frames
    bad, median = alignment_outliers(yaw(deg), np.ones(240, bool), 120.0)
    assert np.flatnonzero(bad).tolist() == list(range(100, 108))
    ang = np.degrees(np.arctan2(median[100:108, 1, 0], median[100:108, 0, 0]))
    np.testing.assert_allclose(ang, np.linspace(0, 30, 240)[100:108], atol=2.0)


def test_fast_real_turns_and_empty_frames_are_not_outliers():
    t = np.arange(480) / 120.0
    bad, _ = alignment_outliers(yaw(1000 * t), np.ones(480, bool), 120.0)  # a somersault's rate
    assert not bad.any()
    present = np.ones(480, bool)
    present[200:230] = False  # frames without points (identity here) are not judged
    R = yaw(360 * t)
    R[~present] = np.eye(3)
    assert not alignment_outliers(R, present, 120.0)[0].any()
    assert not alignment_outliers(yaw(np.zeros(10)), np.ones(10, bool), 120.0)[0].any()  # shorter than a window


@pytest.mark.skipif(not os.path.isfile(SAMPLE), reason="bundled sample missing")
def test_the_samples_misaligned_frames_are_labelled_again():
    from romo_blender.io.c3d_io import read_c3d
    from romo_blender.labelling.networks import label_capture
    from romo_blender.io.capture import Capture
    raw = read_c3d(SAMPLE)
    crop = Capture(positions=raw.positions[60:140], labels=list(raw.labels), frame_rate=raw.frame_rate)
    truth = np.load(SAMPLE.replace(".c3d", ".truth.npz"))["point_marker"][60:140]
    r = label_capture(crop, "production", per_frame=True)
    wrong = ((r.labels != truth) & (truth >= 0)).sum(1)
    assert wrong[94 - 60:102 - 60].max() < 40  # 64-68 per frame with the network's alignment there
