"""Unlabelled trajectories given to a body label no point carries while they move.

Another lab turns production's inner hand marker (IHAND) onto the back of the hand, among
the finger markers: the segmentation sends it to the hand, the body network (shown hand
points at the body's edge as null) leaves it null too, and on validation takes it stayed
unlabelled for the whole take in 5 of 20 other-lab subjects. Its label is then carried by
no point, so neither the rigid check (it learns its pair distances from the take's own
labels) nor the absent check (it moves a present label's points to an empty neighbour)
can give it back.

The layout can. A marker keeps its distance to the markers on its own segment in any pose,
and the generated subjects say within which range (``absent_labels.PairRanges``: sizes,
proportions, every placement the layout's [placement] allows). An unlabelled tracklet that
keeps within those ranges of an empty label's segment partners, in most of its frames,
takes that label in the frames where no other point has it. A prop reflection riding a hand
marker keeps one distance too, and so does a point next to a mislabelled partner (a foot
marker beside a hand label put on the foot): the networks must back the label as well
(mean probability >= MIN_SUPPORT over the tracklet). Where two tracklets fit one label, the
one the networks scored higher for it wins, and every fill is named in the take's report.
"""

from typing import List, Optional

import numpy as np

from .rigid_check import label_positions, taken_labels
from .take_check import TakeSwap
from .votes import probabilities

# Fixed before any result was read (README, "Empty labels filled"); not tuned.
MIN_SECONDS = 0.25  # shorter unlabelled tracklets are flicker, not a marker
FREE_SHARE = 0.9  # the label must be free in this share of the tracklet's frames
PRESENT_SHARE = 0.5  # a partner present in fewer of those frames does not testify
MISFIT_M = 0.02  # median distances outside the partners' ranges by at most this (mean, as absent_labels)
SLACK_M = 0.01  # a frame's distance counts as in range within this of it ...
IN_RANGE_SHARE = 0.8  # ... in this share of the frames
# Chosen on validation takes (seeds 2000-2019: production, grab and 3 markers dropped; README):
# the 4 wrong fills of the distances alone had mean probability <= 0.001, 15 of 18 right ones >= 0.12
MIN_SUPPORT = 0.05
# A run the segmentation put in a hand was scored by the hand network alone, whose columns are
# the finger labels: its probability of every body label is 0 by construction. For the hand's own
# body markers (those riding that hand's wrist) the backing is then the hand network's null: it
# says "not a finger marker" (docs/rules/2026-12-25_empty_fill_hand_segmented.txt, fixed before
# its confirmation; not tuned)
HAND_SHARE = 0.5  # of the run's samples in one hand
HAND_NULL = 0.5  # mean null probability there


def _runs(ids: np.ndarray, open_: np.ndarray, min_len: int):
    """[(rows, cols)] of each tracklet's ``open_`` samples, where they number >= min_len (the
    rigid check may have kept a label on a few of its samples)."""
    t, p = np.nonzero((ids >= 0) & open_)
    k = ids[t, p]
    order = np.argsort(k, kind="stable")
    t, p, k = t[order], p[order], k[order]
    bounds = np.flatnonzero(np.diff(k)) + 1
    out = []
    for rows, cols in zip(np.split(t, bounds), np.split(p, bounds)):
        if len(rows) >= min_len:
            out.append((rows, cols))
    return out


def _fit(pos, X, rows, partners, lo, hi):
    """(mean metres outside the ranges, share of frames in range, partners that testify) of one
    tracklet's points ``pos`` [n, 3] against partners' positions X[rows, partners]; None if no
    partner testifies."""
    d = np.linalg.norm(pos[:, None] - X[rows][:, partners], axis=-1)  # [n, partners], NaN absent
    seen = np.isfinite(d)
    keep = seen.mean(0) >= PRESENT_SHARE
    if not keep.any():
        return None
    d, seen, lo, hi = d[:, keep], seen[:, keep], lo[keep], hi[keep]
    med = np.array([np.median(d[seen[:, j], j]) for j in range(d.shape[1])])
    misfit = float(np.mean(np.maximum(lo - med, 0) + np.maximum(med - hi, 0)))
    with np.errstate(invalid="ignore"):
        inside = (d >= lo - SLACK_M) & (d <= hi + SLACK_M)
    return misfit, float(inside[seen].mean()), int(keep.sum())


def _support(scores, rows, cols, a, parts, hand_of) -> float:
    """The networks' backing of label ``a`` for one run: its mean probability, or, where the
    segmentation put the run in the hand whose wrist ``a`` rides (``hand_of`` [M]: 1 left, 2
    right, 0 neither), the hand network's mean null probability (HAND_NULL's comment)."""
    if parts is not None and hand_of is not None and hand_of[a] > 0:
        if np.mean(parts[rows, cols] == hand_of[a]) >= HAND_SHARE:
            null = float(np.mean(probabilities(scores, rows, cols, scores.shape[2] - 1)))
            return MIN_SUPPORT if null >= HAND_NULL else 0.0
    return float(np.mean(probabilities(scores, rows, cols, a)))


def find_empty_fills(positions, labels, ids, scores, ranges, frame_rate: float, names,
                     locked: Optional[np.ndarray] = None, keep_null: Optional[np.ndarray] = None,
                     parts: Optional[np.ndarray] = None, hand_of: Optional[np.ndarray] = None):
    """(labels [T, P], fills): ``labels`` with unlabelled tracklets given to the body labels
    they fit while no point carries them (a copy; the input unchanged when nothing fits).

    positions [T, P, 3] NaN absent; labels [T, P] (-1 null); ids [T, P] tracklet ids (-1
    absent); scores [T, P, M+1] the per-frame network probabilities (an array or TopScores); ``ranges`` PairRanges;
    ``names`` the layout's marker names; ``locked`` bool [M] labels the artist fixed (never
    filled), ``keep_null`` bool [T, P] samples the artist made null (never labelled). One
    TakeSwap (kind "filled", ``frames`` labelled) per label filled. ``parts`` [T, P] the
    segmentation (0 body, 1 left hand, 2 right hand) and ``hand_of`` [M] the hand each label's
    marker rides (0 none): a hand's body markers the segmentation put in the hand (_support)."""
    labels = np.asarray(labels)
    T, P = labels.shape
    M = ranges.rigid.shape[0]
    taken = taken_labels(labels, T, M)[:, :M]
    fillable = ranges.rigid.any(1)
    if locked is not None:
        fillable &= ~locked
    if T == 0 or not (fillable & ~taken.all(0)).any():
        return labels, []
    open_ = (labels < 0) & np.isfinite(positions).all(2)
    if keep_null is not None:
        open_ &= ~keep_null
    runs = _runs(np.asarray(ids), open_, max(2, int(round(MIN_SECONDS * frame_rate))))
    if not runs:
        return labels, []
    X = label_positions(positions, labels, M)
    candidates = []  # (network score, run index, label, misfit, partners)
    for r, (rows, cols) in enumerate(runs):
        pos = positions[rows, cols]
        free = ~taken[rows]
        for a in np.flatnonzero(fillable & (free.mean(0) >= FREE_SHARE)):
            partners = np.flatnonzero(ranges.rigid[a])
            fit = _fit(pos, X, rows, partners, ranges.lo[a, partners], ranges.hi[a, partners])
            if fit is None or fit[0] > MISFIT_M or fit[1] < IN_RANGE_SHARE:
                continue
            support = _support(scores, rows, cols, a, parts, hand_of)
            if support >= MIN_SUPPORT:
                candidates.append((support, r, int(a), fit[0], fit[2]))
    out = labels.copy()
    filled = {}  # label -> [frames, partners, worst misfit]
    used = set()
    for score, r, a, misfit, votes in sorted(candidates, key=lambda c: (-c[0], c[3])):
        rows, cols = runs[r]
        free = ~taken[rows, a]
        if r in used or free.mean() < FREE_SHARE:
            continue
        used.add(r)
        out[rows[free], cols[free]] = a
        taken[rows[free], a] = True
        f = filled.setdefault(a, [0, votes, 0.0])
        f[0] += int(free.sum())
        f[2] = max(f[2], misfit)
    fills: List[TakeSwap] = [TakeSwap(names[a], "", round(-f[2], 3), f[1], "filled", f[0])
                             for a, f in sorted(filled.items())]
    return out, fills
