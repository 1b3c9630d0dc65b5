"""Gap filling: rigid, spline, relational/pattern fills on synthetic gaps; filled flags."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.errors import RomoError
from romo_blender.io.capture import Capture
from romo_blender.solving.gap_fill import METHODS, RIGID, SPLINE, capture_markers, fill_capture, fill_markers
from romo_blender.synth.takes import generate_take, noise_config, occlusion_mask


@pytest.fixture(scope="module")
def clean():
    tk = generate_take("production", n_frames=600, seed=2, noise="clean")
    return load_layout("production"), tk.truth["markers"].astype(np.float64)


def test_rigid_fill_is_exact_for_rigid_donors(clean):
    L, X = clean
    m = 0  # a head marker: 4 more ride the head
    gap = X.copy()
    gap[100:180, m] = np.nan
    out, meth, rep = fill_markers(gap, L, max_fill_gap=200)
    assert (meth[100:180, m] == RIGID).all() and rep.filled["rigid"] == 80
    assert np.abs(out[100:180, m] - X[100:180, m]).max() < 1e-6
    assert (meth[:100] == 0).all() and np.array_equal(out[:100], X[:100])  # measured untouched


def test_spline_fill_for_short_gap_without_donors(clean):
    L, X = clean
    m = L.parts.index("left_hand")  # a finger marker: no same-joint donors
    gap = X.copy()
    gap[200:206, m] = np.nan
    out, meth, _ = fill_markers(gap, L)
    assert (meth[200:206, m] == SPLINE).all()
    assert np.linalg.norm(out[200:206, m] - X[200:206, m], axis=-1).max() < 0.005


def test_production_gaps_fill_error(clean):
    L, X = clean
    rng = np.random.default_rng(0)
    cfg = noise_config("production")
    cfg.occlusion = {"body": 0.03, "left_hand": 0.1, "right_hand": 0.1}
    occ = occlusion_mask(L, len(X), cfg, rng)
    gap = X + rng.normal(0, 0.0004, X.shape)
    gap[occ] = np.nan
    out, meth, rep = fill_markers(gap, L, max_fill_gap=200)
    err = np.linalg.norm(out - X, axis=-1)[meth > 0]
    assert (meth > 0).sum() > 0.9 * occ.sum()
    assert np.mean(err) < 0.02 and np.median(err) < 0.005
    assert sum(rep.filled.values()) == (meth > 0).sum()
    assert set(np.unique(meth)) <= set(range(len(METHODS)))


def test_max_fill_gap_leaves_long_gaps_and_flags_fills(clean):
    L, X = clean
    pos = X.astype(np.float32).copy()
    pos[50:60, 3] = np.nan
    pos[100:400, 4] = np.nan
    names = list(L.names)
    cap = Capture(positions=pos[:, ::-1].copy(), labels=names[::-1], frame_rate=120.0)
    filled, rep = fill_capture(cap, L, max_fill_gap=100)
    assert filled.labels == names
    assert filled.filled[50:60, 3].all() and not filled.filled[:50].any()
    assert np.isnan(filled.positions[100:400, 4]).all() and rep.too_long == 1
    assert filled.filled.sum() == 10
    # a second pass keeps the flags: filled samples never become measured
    again, _ = fill_capture(filled, L, max_fill_gap=100)
    assert again.filled[50:60, 3].all()


def test_capture_markers_merges_columns_and_rejects_unlabelled():
    L = load_layout("cmu41")
    T = 20
    pos = np.full((T, 3, 3), np.nan, dtype=np.float32)
    pos[:10, 0] = 1.0
    pos[10:, 1] = 2.0
    pos[:, 2] = 3.0
    cap = Capture(positions=pos, labels=[L.names[0], L.names[0], "*7"], frame_rate=120.0)
    X, F = capture_markers(cap, L)
    assert np.allclose(X[:10, 0], 1.0) and np.allclose(X[10:, 0], 2.0)
    assert np.isnan(X[:, 1:]).all() and not F.any()
    with pytest.raises(RomoError):
        capture_markers(Capture(positions=pos, labels=["*1", "*2", "*3"], frame_rate=120.0), L)
