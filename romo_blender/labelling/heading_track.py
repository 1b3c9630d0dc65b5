"""Temporal check of the per-frame alignment.

The alignment network turns every frame on its own. On some poses it is confidently wrong
for a few frames (the bundled sample's frames 94-101: the heading jumps by 90 degrees and
back, 50-68 of 77 labels wrong there, more than the tracklets can outvote), and the
heading guard does not catch it because the wrong fit is a good one. A body does not turn
90 degrees in a tenth of a second: a frame whose alignment is far from the temporal median
of its neighbourhood is labelled again with that median rotation, and keeps it unless the
network's labelling fits clearly better (``labelling.label_capture``).
"""

import numpy as np

from ..body.rotations import (angle_deg, continuous_quaternions, matrix_to_quaternion, median_rotations,
                              quaternion_to_matrix, unit)

WINDOW_S = 0.3  # median window: runs of wrong frames up to ~0.15 s are outvoted
# a frame's relabelling with the median keeps its labels unless it fits this much worse than
# the network's rotation: a wrong heading can fit as well as the right one (the sample's
# frames 98-100: 0.915-0.927 against 0.914-0.919), the temporal prior breaks the tie
FIT_MARGIN = 0.02
MAX_JUMP_DEG = 45.0  # a frame this far from its window's median rotation is checked again


def alignment_outliers(rotations: np.ndarray, present: np.ndarray, frame_rate: float,
                       window_s: float = WINDOW_S, max_jump_deg: float = MAX_JUMP_DEG):
    """(bool [T]: frames with points whose alignment [T, 3, 3] is more than ``max_jump_deg``
    from the median of a ``window_s`` window, float32 [T, 3, 3]: that median rotation)."""
    T = len(rotations)
    window = max(3, int(round(window_s * frame_rate)) | 1)
    present = np.asarray(present, bool)
    bad = np.zeros(T, bool)
    median = np.array(rotations, np.float32)
    idx = np.flatnonzero(present)  # frames without points have no alignment: left out
    if len(idx) < window:
        return bad, median
    q = continuous_quaternions(unit(matrix_to_quaternion(np.asarray(rotations, np.float64)[idx])))
    med = median_rotations(q[:, None], window)[:, 0]
    bad[idx] = angle_deg(q, med) > max_jump_deg
    median[idx] = quaternion_to_matrix(med)
    return bad, median
