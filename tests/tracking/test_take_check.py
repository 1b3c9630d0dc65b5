"""The take-level anatomy check: whole-take swaps found from the layout, not the take's labels."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.synth.takes import generate_take
from romo_blender.tracking.take_check import apply_permutation, find_take_swaps, take_template


@pytest.fixture(scope="module")
def take():
    layout = load_layout("cmu41")
    t = generate_take(layout, n_frames=300, seed=3, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    return layout, take_template(layout), t.capture.positions, np.where(truth >= 0, truth, -1)


def swapped(labels, layout, a, b):
    i, j = layout.index(a), layout.index(b)
    out = labels.copy()
    out[labels == i], out[labels == j] = j, i
    return out


def test_clean_take_is_left_alone(take):
    layout, template, pos, labels = take
    perm, swaps = find_take_swaps(pos, labels, template)
    assert swaps == [] and (perm == np.arange(layout.n_markers)).all()


@pytest.mark.parametrize("a, b", [("LTHI", "LKNE"), ("RSHN", "RANK"), ("LELB", "RELB"), ("LFWT", "LBWT")])
def test_injected_whole_take_swap_is_restored(take, a, b):
    layout, template, pos, labels = take
    bad = swapped(labels, layout, a, b)
    perm, swaps = find_take_swaps(pos, bad, template)
    assert [(s.a, s.b) for s in swaps] == [(a, b)] or [(s.b, s.a) for s in swaps] == [(a, b)]
    assert swaps[0].agreement < -0.4 and f"{swaps[0].a} and {swaps[0].b} look swapped" in swaps[0].message()
    np.testing.assert_array_equal(apply_permutation(bad, perm), labels)


def test_labels_the_artist_fixed_are_never_swapped(take):
    layout, template, pos, labels = take
    bad = swapped(labels, layout, "LTHI", "LKNE")
    locked = np.zeros(layout.n_markers, bool)
    locked[layout.index("LKNE")] = True
    _, swaps = find_take_swaps(pos, bad, template, locked=locked)
    assert all("LKNE" not in (s.a, s.b) for s in swaps)


def test_empty_and_tiny_takes(take):
    layout, template, pos, labels = take
    _, swaps = find_take_swaps(pos[:0], labels[:0], template)
    assert swaps == []
    _, swaps = find_take_swaps(pos[:2], np.full_like(labels[:2], -1), template)
    assert swaps == []
