"""The subject check: labels against a calibrated subject's re-created markers."""

import numpy as np
import pytest

from romo_blender.errors import RomoError
from romo_blender.tracking.subject_check import SubjectCheckParams, marker_thresholds, subject_relabel


def _scene(T=200, N=6, seed=0, noise=0.001):
    """Re-created places of N labels moving over T frames, and points measured there (point p
    is label p; two ghost columns far from every label)."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.3, 0.3, (N, 3))
    t = np.linspace(0, 2 * np.pi, T)[:, None, None]
    pred = base[None] + 0.2 * np.sin(t + base[None, :, :1])
    pts = pred + rng.normal(0, noise, pred.shape)
    ghosts = pred[:, :2] + np.array([0.5, 0.5, 0.5])
    positions = np.concatenate([pts, ghosts], axis=1).astype(np.float32)
    labels = np.concatenate([np.tile(np.arange(N), (T, 1)), np.full((T, 2), -1)], axis=1)
    return positions, labels, pred.astype(np.float32)


def test_correct_labels_and_ghosts_stay():
    positions, labels, pred = _scene()
    new, changed, conf = subject_relabel(positions, labels, pred)
    assert not changed.any()
    assert (new == labels).all()


def test_swap_and_null_are_mended_ghost_and_lock_kept():
    positions, labels, pred = _scene()
    truth = labels.copy()
    wrong = labels.copy()
    wrong[10:40, 0], wrong[10:40, 1] = 1, 0  # a swap of two labels for 30 frames
    wrong[50:60, 2] = -1  # the labeller left label 2's point null
    wrong[70:75, 3] = -1
    wrong[70:75, 6] = 3  # a ghost took label 3, its own point null
    locked = np.zeros_like(labels, bool)
    locked[20, 0] = locked[20, 1] = True  # the artist fixed frame 20 this way: it stays
    new, changed, conf = subject_relabel(positions, wrong, pred, locked=locked)
    expect = truth.copy()
    expect[20, 0], expect[20, 1] = 1, 0
    assert (new == expect).all()
    assert changed.sum() == (wrong != expect).sum()
    # a label the check gave is sure (the points sit 1 mm from their places); a sample it
    # made null (the ghost) and an unchanged one have no confidence of the check's
    gave = changed & (new >= 0)
    assert ((conf[gave] > 0.8) & (conf[gave] <= 1)).all()
    assert np.isnan(conf[~gave]).all()


def test_a_sample_within_its_markers_own_spread_is_kept():
    """A marker the subject fits loosely (a real take's soft tissue) releases only what is off
    for it: 2.5 cm with a median of 0.8 cm stays (4 x 0.8 = 3.2 cm), 4 cm goes."""
    positions, labels, pred = _scene(noise=0.0)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(len(pred), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    positions[:, 4] = pred[:, 4] + 0.008 * d
    positions[30, 4] = pred[30, 4] + 0.025 * d[30]
    positions[31, 4] = pred[31, 4] + 0.04 * d[31]
    new, changed, conf = subject_relabel(positions, labels, pred)
    # released at 31, nothing better there, and its label is free: it gets it back
    assert not changed.any()
    th = marker_thresholds(np.linalg.norm(positions[:, :6] - pred, axis=2), labels[:, :6], 6, SubjectCheckParams())
    assert th[4] == pytest.approx(0.032, abs=1e-3)
    assert th[0] == pytest.approx(0.01)


def test_a_released_sample_yields_to_a_better_point():
    positions, labels, pred = _scene()
    labels = labels.copy()
    positions[5:9, 5] += np.float32(0.05)  # label 5's sample 5 cm off, its true point a ghost column
    positions[5:9, 7] = pred[5:9, 5]
    new, changed, conf = subject_relabel(positions, labels, pred)
    assert (new[5:9, 7] == 5).all() and (new[5:9, 5] == -1).all()
    assert changed.sum() == 8


def test_no_recreated_place_keeps_the_label():
    positions, labels, pred = _scene()
    pred = pred.copy()
    pred[:, 2] = np.nan
    labels = labels.copy()
    labels[0:5, 2] = -1
    new, changed, conf = subject_relabel(positions, labels, pred)
    assert not changed.any()


@pytest.mark.parametrize("kw", [dict(release=0.0), dict(release=float("nan")), dict(release_scale=-1.0)])
def test_bad_parameters_are_named(kw):
    positions, labels, pred = _scene(T=5)
    with pytest.raises(RomoError, match="subject check"):
        subject_relabel(positions, labels, pred, SubjectCheckParams(**kw))


def test_mismatched_shapes_are_named():
    positions, labels, pred = _scene(T=5)
    with pytest.raises(RomoError, match="frames"):
        subject_relabel(positions, labels, pred[:4])
