"""The labelling stage's code as it was before this session's levers (issue 21), for the
bench's rows beside them: the stored probabilities converted by numpy's astype (its slow
path for float16 subnormals) and the rigid check's pair medians by a full sort. Both give
the same values as today's code (tests/labelling/test_half.py, tests/tracking/
test_tracklet_stage.py); only the time differs."""

import numpy as np

from ...labelling import networks
from ...tracking import rigid_check
from .swapped import swapped


def _astype_float16(x):
    return np.asarray(x, dtype=np.float32).astype(np.float16)


def _sorted_medians(d):
    count = np.isfinite(d).sum(0)
    srt = np.sort(d, axis=0)  # NaN last
    lo = np.take_along_axis(srt, np.maximum(count - 1, 0)[None] // 2, 0)[0]
    hi = np.take_along_axis(srt, np.maximum(count, 1)[None] // 2, 0)[0]
    return np.where(count > 0, 0.5 * (lo + np.where(count > 1, hi, lo)), np.nan)


def astype_store():
    """labelling.networks stores probabilities with numpy's astype (before labelling.half)."""
    return swapped(networks, "to_float16", _astype_float16)


def sorted_medians():
    """The rigid check's medians by np.sort (before its np.partition)."""
    return swapped(rigid_check, "_medians", _sorted_medians)


CODE_LEVERS = {"astype_store": astype_store, "sorted_medians": sorted_medians}
