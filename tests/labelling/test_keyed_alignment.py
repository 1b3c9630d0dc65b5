"""The alignment on key frames: slerped where keys agree, the network's own elsewhere."""

import numpy as np
import pytest

from romo_blender.errors import RomoError
from romo_blender.labelling.keyed_alignment import key_stride, keyed_rotations
from tests.labelling.test_heading_track import yaw


class Network:
    """A stand-in alignment network that returns known rotations and counts the frames it saw."""

    def __init__(self, R):
        self.R, self.seen = np.asarray(R, np.float32), []

    def __call__(self, idx):
        self.seen.extend(np.asarray(idx).tolist())
        return self.R[idx]


def test_key_stride_follows_the_frame_rate():
    assert [key_stride(r, 40) for r in (120.0, 240.0, 60.0, 40.0, 30.0)] == [3, 6, 2, 1, 1]
    assert key_stride(120.0, 0) == key_stride(120.0) == 1  # every frame (the default)
    assert key_stride(float("nan"), 40) == 1
    with pytest.raises(RomoError, match="key frames"):
        key_stride(120.0, -5)


def test_stride_one_is_the_network_on_every_frame():
    net = Network(yaw(np.linspace(0, 90, 50)))
    np.testing.assert_array_equal(keyed_rotations(net, np.ones(50, bool), 1), net.R)
    assert net.seen == list(range(50))


def test_a_smooth_turn_is_slerped_between_keys():
    true = yaw(np.linspace(0, 120, 256))  # ~0.5 deg a frame
    net = Network(true)
    R = keyed_rotations(net, np.ones(256, bool), 3)
    assert sorted(net.seen) == sorted(set(range(0, 256, 3)) | {255})
    np.testing.assert_allclose(R, true, atol=1e-5)


def test_keys_that_disagree_leave_their_frames_to_the_network():
    deg = np.linspace(0, 30, 60)
    noisy = yaw(deg)
    noisy[30] = yaw(deg[30] + 180)  # the network flips on a key
    noisy[31] = yaw(deg[31] + 7)  # and is 7 degrees off on a frame between keys
    net = Network(noisy)
    R = keyed_rotations(net, np.ones(60, bool), 3)
    for f in (28, 29, 31, 32):  # the flipped key's gaps: the network's own rotations
        np.testing.assert_array_equal(R[f], net.R[f])
    np.testing.assert_allclose(R[10], yaw(deg[10]), atol=1e-5)  # elsewhere the slerp


def test_frames_without_points_are_not_slerped_across():
    true = yaw(np.linspace(0, 10, 30))
    present = np.ones(30, bool)
    present[13] = False
    net = Network(true)
    keyed_rotations(net, present, 3)
    assert {13, 14}.issubset(net.seen)  # 12 and 15 are keys; the frames between ran
    assert 16 not in net.seen


def test_a_frames_rotation_does_not_depend_on_its_chunk():
    from romo_blender.labelling.keyed_alignment import span_rotations
    true = yaw(20 * np.sin(np.arange(100) / 8))  # curved: a slerp from other keys differs
    present = np.ones(100, bool)
    whole = span_rotations(np.arange(100), 100, 3, Network(true), present)
    for size in (7, 10, 64):
        parts = [span_rotations(np.arange(a, min(100, a + size)), 100, 3, Network(true), present)
                 for a in range(0, 100, size)]
        np.testing.assert_allclose(np.concatenate(parts), whole, atol=1e-6)
    np.testing.assert_allclose(whole, true, atol=1e-2)
