"""A label held by points that do not move with its segment, given to the unlabelled
trajectory that does.

The empty-label fill (empty_labels.py) gives a label to an unlabelled trajectory only where
no point carries it. Often one does, wrongly: a neighbour's marker or a ghost holds the
label for a stretch of the take while the true marker's trajectory stays unlabelled beside
it (validation 7311: the mid-waist marker held LUPA for the whole take while the upper arm's
own point stayed null; 7336: a ghost held RIWR in 271 of 300 frames). A marker keeps its
distance to the other markers of its segment in every pose; a point on another segment does
not as the joint between them moves (nor does a ghost). So where, over an unlabelled run's frames, the label's holder's
distances to the label's segment markers (body or hand ones: a hand's body markers share
their segment with a finger marker on the back of the hand) spread (quartile range) more
than twice the run's, for every such partner and by GAIN_M together, and the run also fits
the generated ranges of the label's body partners and is backed by the networks (the fill's
tests), the run takes the label in its frames and the holder's samples there become
unlabelled. A joint that barely moves in the run leaves both alike, and nothing changes.
Rounds repeat (MAX_ROUNDS): a label freed so may be contested in turn.
"""

import warnings
from typing import Optional

import numpy as np

from . import empty_labels as fill
from .rigid_check import label_positions, taken_labels
from .segment_swaps import MIN_PARTNERS, _spreads, exchanged_is_steadier
from .take_check import TakeSwap

# Fixed before the confirmation (docs/rules/2026-12-25_contested_labels.txt); not tuned.
HELD_SHARE = 0.9  # the label is held by some point in this share of the run's frames
PRESENT_SHARE = 0.5  # a partner present in fewer of the run's frames does not testify
GAIN_M = 0.01  # the holder's spreads exceed the run's by this much in sum (metres)
MAX_ROUNDS = 3
# docs/rules/2026-12-26_contested_one_partner.txt: a label with one partner on its segment (a
# thigh's LTHI beside LKNE) is contested only where the run's spread is below ONE_RATIO of the
# holder's, and never a label riding a wrist: a prop's reflection rides the hand rigidly and
# one partner cannot tell it from the marker (validation 7313: a ghost took ROHAND so)
ONE_RATIO = 0.25


def _steadier(pos, X, rows, a, partners, alone: bool = False):
    """(holder's summed spread, run's) over the partners that testify, or None where the run is
    not steadier as the segment check asks of an exchange (segment_swaps: quartile spreads over
    the frames with both, every partner, RATIO), by GAIN_M here; ``alone``: one partner may
    testify, the run's spread then below ONE_RATIO of the holder's."""
    Y = np.concatenate([X[rows], pos[:, None]], axis=1)  # the run as one more label, last
    run = Y.shape[1] - 1
    spreads = [s for s in (_spreads(Y, a, run, x) for x in partners) if s is not None]
    if alone and len(spreads) == 1:
        own, moved = spreads[0]
        steadier = moved < ONE_RATIO * own and own - moved > GAIN_M
    else:
        steadier = exchanged_is_steadier(spreads, GAIN_M)
    if not steadier:
        return None
    hold, moved = np.array(spreads).sum(0)
    return float(hold), float(moved)


def find_contested(positions, labels, ids, scores, ranges, frame_rate: float, layout,
                   parts: Optional[np.ndarray] = None, hand_of: Optional[np.ndarray] = None,
                   locked: Optional[np.ndarray] = None, keep_null: Optional[np.ndarray] = None):
    """(labels [T, P], changes): ``labels`` with contested body labels given to the unlabelled
    runs that move with their segment (a copy; the input itself where nothing changes).
    Arguments as empty_labels.find_empty_fills (``layout`` for the markers' segments and parts);
    ``locked`` labels (the artist's) are never contested, ``keep_null`` samples never labelled.
    One TakeSwap (kind "contested", ``frames`` relabelled, agreement the share of the spread
    removed) per label and run."""
    labels = np.asarray(labels)
    T, P = labels.shape
    M = layout.n_markers
    joints = np.asarray(layout.joints)
    body = np.array([p == "body" for p in layout.parts])
    open_ok = np.isfinite(positions).all(2)
    if keep_null is not None:
        open_ok &= ~keep_null
    contestable = body.copy()  # partners are asked per run (two at least on the label's segment)
    if locked is not None:
        contestable &= ~locked
    # one partner is enough away from the wrists (known only where hand_of is given)
    alone = np.zeros(M, bool) if hand_of is None else np.asarray(hand_of) == 0
    need = np.where(alone, 1, MIN_PARTNERS)
    min_len = max(2, int(round(fill.MIN_SECONDS * frame_rate)))
    out, changes = labels, []
    for _ in range(MAX_ROUNDS if T else 0):
        runs = fill._runs(np.asarray(ids), (out < 0) & open_ok, min_len)
        if not runs:
            break
        X = label_positions(positions, out, M)
        taken = taken_labels(out, T, M)[:, :M]
        found = []  # (gain, run index, label, share of the spread removed)
        for r, (rows, cols) in enumerate(runs):
            pos = positions[rows, cols]
            asked = np.flatnonzero(contestable & (taken[rows].mean(0) >= HELD_SHARE))
            if not len(asked):
                continue
            # the fill's range test first, for every label at once (most are far from the run):
            # the run's median distance to each label and which labels are there to testify
            d = np.linalg.norm(pos[:, None] - X[rows], axis=-1)  # [n, M], NaN where the label is absent
            present = np.isfinite(d).mean(0) >= PRESENT_SHARE
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a label never present: NaN
                med = np.nanmedian(d, axis=0)
            testify = (joints[asked][:, None] == joints[None]) & present[None] & (np.arange(M)[None] != asked[:, None])
            on_body = testify & body[None]
            with np.errstate(invalid="ignore"):
                off = np.maximum(ranges.lo[asked] - med[None], 0) + np.maximum(med[None] - ranges.hi[asked], 0)
            misfit = np.where(on_body, off, 0.0).sum(1) / np.maximum(on_body.sum(1), 1)
            # as fill._fit's misfit test below (exactly), and enough partners to testify
            near = (testify.sum(1) >= need[asked]) & ((on_body.sum(1) == 0) | (misfit <= fill.MISFIT_M))
            for a, partners in ((int(asked[k]), np.flatnonzero(testify[k])) for k in np.flatnonzero(near)):
                bp = partners[body[partners]]
                got = _steadier(pos, X, rows, a, partners, bool(alone[a]))
                if got is None:
                    continue
                fit = fill._fit(pos, X, rows, bp, ranges.lo[a, bp], ranges.hi[a, bp]) if len(bp) else None
                if fit is not None and (fit[0] > fill.MISFIT_M or fit[1] < fill.IN_RANGE_SHARE):
                    continue
                if fill._support(scores, rows, cols, a, parts, hand_of) < fill.MIN_SUPPORT:
                    continue
                found.append((got[0] - got[1], r, int(a), 1.0 - got[1] / got[0]))
        if not found:
            break
        out = out.copy()
        runs_used, labels_used = set(), set()
        for gain, r, a, share in sorted(found, reverse=True):
            if r in runs_used or a in labels_used:
                continue
            runs_used.add(r)
            labels_used.add(a)
            rows, cols = runs[r]
            frame = np.zeros(T, bool)
            frame[rows] = True
            out[frame[:, None] & (out == a)] = -1  # the holder's samples in the run's frames
            out[rows, cols] = a
            changes.append(TakeSwap(layout.names[a], "", round(share, 3), 0, "contested", int(len(rows))))
    return out, changes
