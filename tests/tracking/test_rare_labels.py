"""A minor label's tracklet joined to the steady label's path it runs on into."""

import numpy as np

from romo_blender.tracking.rare_labels import join_minor_tracklets


def two_markers(frames=300):
    """Two points 10 cm apart moving on smooth curves; labels 0 and 1, tracklets 0 and 1."""
    t = np.arange(frames)[:, None]
    a = np.concatenate([0.3 * np.sin(t / 20), 0.2 * np.cos(t / 30), 1 + 0 * t], 1)
    pos = np.stack([a, a + [0.1, 0, 0]], 1).astype(np.float32)
    labels = np.tile([0, 1], (frames, 1)).astype(np.int32)
    ids = np.tile([0, 1], (frames, 1)).astype(np.int32)
    return pos, labels, ids


def minor_start(frames=120):
    """Label 0's path labelled 2 (of 4 labels; 2 and 3 never held otherwise) for its first
    ``frames`` of 300, as its own tracklet (where a split cut the path)."""
    pos, truth, ids = two_markers()
    labels = truth.copy()
    labels[:frames, 0] = 2
    ids[:frames, 0] = 5
    return pos, truth, labels, ids


def test_minor_start_of_a_path_takes_the_label_it_runs_on_into():
    pos, truth, labels, ids = minor_start()
    new, joined = join_minor_tracklets(pos, labels, ids, 4, 0.5)
    assert joined == 1
    np.testing.assert_array_equal(new, truth)


def test_a_path_that_does_not_run_on_a_held_label_a_fix_and_a_steady_label_stay():
    pos, truth, labels, ids = minor_start()
    far = pos.copy()
    far[:120, 0] += [0, 0, 0.05]  # 5 cm off where label 0's path continues: another marker
    assert join_minor_tracklets(far, labels, ids, 4, 0.5)[1] == 0
    held = labels.copy()
    held[3, 1] = 0  # label 0 held elsewhere in the tracklet's frames
    assert join_minor_tracklets(pos, held, ids, 4, 0.5)[1] == 0
    locked = np.zeros(labels.shape, bool)
    locked[4, 0] = True  # the artist fixed one of its samples
    assert join_minor_tracklets(pos, labels, ids, 4, 0.5, locked=locked)[1] == 0
    assert join_minor_tracklets(pos, labels, ids, 4, 0.3)[1] == 0  # 120 of 300 frames is not minor under 30 %


def test_no_minor_labels_and_empty_takes():
    pos, truth, ids = two_markers()
    new, joined = join_minor_tracklets(pos, truth, ids, 2, 0.5)
    assert joined == 0 and (new == truth).all()
    new, joined = join_minor_tracklets(pos[:0], truth[:0], ids[:0], 2, 0.5)
    assert joined == 0 and new.shape == (0, 2)
