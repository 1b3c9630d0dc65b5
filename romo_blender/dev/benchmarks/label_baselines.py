"""The labelling stage's code as it was before the levers of issue 21, for the bench's rows
beside them: the stored probabilities converted by numpy's astype (its slow path for
float16 subnormals), the rigid check's pair medians by a full sort and of every pair (no
distance prefilter), the per-frame centres by np.nanmedian, the chunks started in step with
the loop storing them (none queued), the placement variants' probe fits one after another,
the rigid check's passes in one piece.
Each gives the same values as today's code (tests/labelling/test_half.py,
test_masked_median.py, tests/tracking/test_tracklet_stage.py, test_rigid_relabel.py,
tests/test_onnx_sessions.py); only the time differs."""

import warnings

import numpy as np

from ... import onnx_sessions
from ...labelling import networks, placement_variants, top_scores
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


def nanmedian_centre(points, mask):
    """labelling.networks.masked_median as it was: np.nanmedian of the real points."""
    x = np.where(mask[..., None], points, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nan_to_num(np.nanmedian(x, axis=1)).astype(np.float32)


def _every_pair(d, count, max_distance):
    return np.ones(d.shape[1], bool)


def astype_store():
    """The stored probabilities converted by numpy's astype (before labelling.half)."""
    return swapped(top_scores, "to_float16", _astype_float16)


def sorted_medians():
    """The rigid check's medians by np.sort (before its np.partition)."""
    return swapped(rigid_check, "_medians", _sorted_medians)


def nanmedian_centres():
    """The per-frame centres by np.nanmedian (before masked_median's sort)."""
    return swapped(networks, "masked_median", nanmedian_centre)


def every_pair_medians():
    """The rigid check's medians of every pair (before its distance prefilter)."""
    return swapped(rigid_check, "_may_be_near", _every_pair)


def lockstep_chunks():
    """No chunk queued past the running ones (before onnx_sessions.QUEUED)."""
    return swapped(onnx_sessions, "QUEUED", 0)


def serial_probes():
    """The placement variants' probe fits one after another (before FIT_THREADS)."""
    return swapped(placement_variants, "FIT_THREADS", 1)


def one_piece_rigid_check():
    """The rigid check's passes in one piece (before its halves side by side, PASS_THREADS)."""
    return swapped(rigid_check, "PASS_THREADS", 1)


# the levers of the networks' loop, in both labelling rows
LOOP_LEVERS = {"astype_store": astype_store, "nanmedian_centres": nanmedian_centres,
               "lockstep_chunks": lockstep_chunks, "serial_probes": serial_probes}
CODE_LEVERS = {**LOOP_LEVERS, "sorted_medians": sorted_medians, "every_pair_medians": every_pair_medians,
               "one_piece_rigid_check": one_piece_rigid_check}
