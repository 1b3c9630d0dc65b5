"""The bundled layouts' stored distance ranges are what the generator draws, and a layout whose
content differs from the stored one has its ranges drawn, not read."""

from dataclasses import replace

import numpy as np
import pytest

from romo_blender.body.layouts import available_layouts, load_layout
from romo_blender.tracking import pair_range_table as T


@pytest.mark.parametrize("name", available_layouts())
def test_stored_ranges_are_what_the_generator_draws(name):
    layout = load_layout(name)
    stored = T.stored(layout)
    assert stored is not None, f"{name}: no stored ranges for this layout; run python tools/pair_ranges.py"
    drawn = T.drawn(layout)
    assert np.array_equal(stored, drawn), (
        f"{name}: the stored ranges differ from what the generator draws now "
        f"(max {np.nanmax(np.abs(stored - drawn)):.4g} m); run python tools/pair_ranges.py")


def test_a_changed_layout_draws_its_own_ranges():
    layout = load_layout("pig")
    moved = layout.offsets.copy()
    moved[layout.index("RTIB")] *= 0.5  # a lab's shank marker nearer the joint
    other = replace(layout, offsets=moved)
    assert T.fingerprint(other) != T.fingerprint(layout)
    assert T.stored(other) is None
    lo, hi = T.ranges(other)
    base_lo, base_hi = T.ranges(layout)
    r, k = layout.index("RTIB"), layout.index("RKNE")
    assert lo.shape == base_lo.shape and not np.isclose(lo[r, k], base_lo[r, k])
    assert np.array_equal(lo[r], lo[:, r]) and np.all(hi >= lo)


def test_a_damaged_table_is_drawn_again(tmp_path, monkeypatch):
    layout = load_layout("pig")
    (tmp_path / "pig.npz").write_bytes(b"not a table")
    monkeypatch.setattr(T, "TABLE_DIR", str(tmp_path))
    assert T.stored(layout) is None
    lo, hi = T.ranges(layout)
    assert lo.shape == (layout.n_markers, layout.n_markers)
