"""The generated subjects' marker-distance ranges of each bundled layout, stored with it.

The empty-label fill and the contested-label check test a run against the distances that
SUBJECTS generated subjects show between markers (take_check.subject_distances). Drawing
them took 0.6-1.3 s on 2 cores in every process that labels a take, a fifth of the sample's
whole ``process`` (issue 21). They depend only on the layout's content and the generator, so
each bundled layout ships them (``body/layouts/ranges/<name>.npz``) under a fingerprint of
that content; a layout that differs (a user's TOML, an edited one) has them drawn as before.
``tests/tracking/test_pair_range_table.py`` draws them again and fails when the generator
has moved; ``python tools/pair_ranges.py`` writes them again.
"""

import hashlib
import os
from typing import Optional, Tuple

import numpy as np

from .take_check import SUBJECT_SEED, SUBJECTS, subject_distances

RANGE_PCT = (0.5, 99.5)
TABLE_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "body", "layouts", "ranges")


def fingerprint(layout) -> str:
    """The layout's digest (its markers and placement table) with the subject count, seed
    and percentiles."""
    return hashlib.sha256(f"{layout.digest()} {SUBJECTS} {SUBJECT_SEED} {RANGE_PCT}".encode()).hexdigest()


def drawn(layout) -> np.ndarray:
    """[2, M, M] float64: the RANGE_PCT percentiles of the generated subjects' distances."""
    return np.percentile(subject_distances(layout).astype(np.float64), RANGE_PCT, axis=0)


def table_path(layout) -> str:
    return os.path.join(TABLE_DIR, f"{layout.name}.npz")


def stored(layout) -> Optional[np.ndarray]:
    """The layout's shipped ranges where its fingerprint matches, else None."""
    path = table_path(layout)
    if not os.path.isfile(path):
        return None
    try:
        with np.load(path) as z:
            if str(z["fingerprint"]) != fingerprint(layout):
                return None
            out = np.array(z["ranges"], np.float64)
    except (OSError, KeyError, ValueError):
        return None  # a damaged table costs the draw, never the labels
    n = layout.n_markers
    return out if out.shape == (2, n, n) else None


def ranges(layout) -> Tuple[np.ndarray, np.ndarray]:
    """(lo, hi) [M, M]: stored where they can be, drawn otherwise."""
    out = stored(layout)
    if out is None:
        out = drawn(layout)
    return out[0], out[1]


def write(layout) -> str:
    """Draw ``layout``'s ranges and store them beside the bundled layouts."""
    os.makedirs(TABLE_DIR, exist_ok=True)
    path = table_path(layout)
    np.savez_compressed(path, ranges=drawn(layout), fingerprint=np.array(fingerprint(layout)))
    return path
