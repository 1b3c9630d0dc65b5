"""Tracklets of a minor label joined to the steady label's path they continue.

A label held in under MINOR_SHARE of a take's frames is seldom right for a tracklet that
runs on into another label's path: on a shared running take (a reduced Plug-in Gait set,
no shank markers) the RKNE point was labelled RTIB, a marker the lab never placed, for its
first 35 frames and RKNE from there on; on a shared static calibration a wrist marker was
the absent forearm marker for 26 of 94 frames. The tracklets were cut where the per-frame
labels changed. Such a tracklet whose path runs on, in the next frame past either end,
into a sample of a steady label (held in at least MINOR_SHARE of the frames) that is not
held anywhere in the tracklet's frames takes that label: one marker's trajectory, one
label. "Runs on": that sample lies within CONTINUE_M of where constant velocity from the
tracklet's last two samples puts it (1.9 mm at the running take's join; neighbouring body
markers are centimetres apart).
"""

from typing import Optional, Tuple

import numpy as np

from .rigid_check import held_share

CONTINUE_M = 0.01
MINOR_SHARE = 0.5  # chosen on validation takes (README, reduced sets)


def _continuation(positions, out, rows, cols, end: int, step: int, usable) -> Tuple[float, int]:
    """(miss, label) of the best usable label whose sample in the frame past ``end`` (``step``
    +1 after the last frame, -1 before the first) continues the tracklet's path; (inf, -1)."""
    T = out.shape[0]
    nxt = rows[end] + step
    if not 0 <= nxt < T:
        return np.inf, -1
    x = positions[rows[end], cols[end]]
    inner = end - step  # the tracklet's sample before its end, for the velocity
    if 0 <= inner < len(rows) and abs(int(rows[inner]) - int(rows[end])) == 1:
        x = 2 * x - positions[rows[inner], cols[inner]]
    cand = np.flatnonzero((out[nxt] >= 0) & np.isfinite(positions[nxt]).all(-1))
    cand = cand[usable[out[nxt, cand]]]
    if len(cand) == 0:
        return np.inf, -1
    miss = np.linalg.norm(positions[nxt, cand] - x, axis=-1)
    k = int(np.argmin(miss))
    return float(miss[k]), int(out[nxt, cand[k]])


def join_minor_tracklets(positions: np.ndarray, labels: np.ndarray, ids: np.ndarray, n_labels: int,
                         minor_share: float = MINOR_SHARE, locked: Optional[np.ndarray] = None,
                         joinable: Optional[np.ndarray] = None) -> Tuple[np.ndarray, int]:
    """(labels int32 [T, P], tracklets joined). positions [T, P, 3] NaN absent, labels [T, P]
    (-1 none), ids [T, P] tracklet ids (-1 none); ``locked`` bool [T, P] user fixes: a
    tracklet holding one is left as it is; ``joinable`` bool [n_labels]: the labels that may
    join or be joined (None: all)."""
    labels = np.asarray(labels, np.int32)
    out = labels.copy()
    held = held_share(labels, n_labels)
    minor = (held > 0) & (held < minor_share)
    if joinable is not None:
        minor &= np.asarray(joinable, bool)
    if not minor.any():
        return out, 0
    sel = (labels >= 0) & (ids >= 0)
    sel[sel] = minor[labels[sel]]
    t, p = np.nonzero(sel)
    if len(t) == 0:
        return out, 0
    k = ids[t, p]
    order = np.lexsort((t, k))
    t, p, k = t[order], p[order], k[order]
    bounds = np.flatnonzero(np.r_[True, k[1:] != k[:-1], True])
    usable = held >= minor_share  # steady labels only take a path over
    if joinable is not None:
        usable &= np.asarray(joinable, bool)
    joined = 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        rows, cols = t[a:b], p[a:b]
        if locked is not None and locked[rows, cols].any():
            continue
        best = min(_continuation(positions, out, rows, cols, len(rows) - 1, 1, usable),
                   _continuation(positions, out, rows, cols, 0, -1, usable))
        miss, lab = best
        if lab < 0 or miss >= CONTINUE_M or (out[rows[0]:rows[-1] + 1] == lab).any():
            continue
        out[rows, cols] = lab
        joined += 1
    return out, joined
