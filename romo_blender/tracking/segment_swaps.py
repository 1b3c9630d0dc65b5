"""Whole-take swaps of two neighbouring markers on adjacent segments, found by which segment
each one moves with.

The elbow's two markers sit 5 cm apart, one on the upper arm (LELB), one on the forearm
(LBEL). A subject whose pair is turned a little about the elbow can get them swapped by the
networks in every frame (validation seeds 7103 and 7135: the whole take, 3.5 body F1 each),
and then the rigid check learns the swap as the take's own geometry, and the layout's
distance orderings (take_check.py) cannot tell two points 5 cm apart. Their segments can:
a marker keeps its distance to the markers of its own segment in every pose, and changes it
to the other segment's as the joint between them bends. So for each such pair (markers of a
parent and child segment nearer than ``PAIR_M`` in the template) this compares how much the
two labels' distances to each segment's other markers spread over the take, as labelled and
exchanged; the pair is exchanged for the whole take where that is clearly steadier. It needs
no template distance, so it holds for any lab's placement; a take whose joint never bends
leaves both ways alike and nothing changes. The same holds for one marker's left and right on
mirrored limb segments (a shank marker labelled as the other leg's moves with the other leg).
"""

from typing import List, Optional

import numpy as np

from ..body.skeleton import JOINT_NAMES, PARENTS, forward_kinematics, mirror_name
from ..body.subject import reference_subject
from .take_check import TakeSwap, _by_label, sample_rows

PAIR_M = 0.12  # neighbours on adjacent segments nearer than this in the template are checked
MIN_FRAMES = 30  # sampled frames with both points and a partner, else the partner says nothing
# a distance's spread: its HIGH-th less its LOW-th percentile over the take (the quartiles: a
# label wrong in a fifth of the frames, or a partner's, leaves it as it is)
LOW, HIGH = 25, 75
# Exchanged only where the exchanged labels' spread is below RATIO of the labels' own and
# lower by GAIN_M (a joint that barely bends leaves both alike).
RATIO = 0.5
GAIN_M = 0.003
# Nor with fewer partners testifying in all: one partner's distance is moved by any other label
# that is wrong (cmu41's RSHO / RUPA, with RELB its one partner, looked swapped whenever LUPA / RUPA
# or LELB / RELB were: 11 wrong swaps in 280 injected on validation seeds 2000-2009)
MIN_PARTNERS = 2
# A left / right pair is checked only on segments with this many other body markers each: with
# one (a thigh's LTHI beside LKNE) the thigh's two labels cannot say which of them crossed over,
# and both pairs looked swapped when one was (true labels, seeds 7360-7379: LKNE / RKNE exchanged
# whenever LTHI / RTHI was injected)
COUNTERPART_PARTNERS = 2


def _counterparts(layout, a: int, b: int, body) -> bool:
    """a and b are one marker's left and right (LTHI / RTHI) on mirrored limb segments that
    hold at least COUNTERPART_PARTNERS other body markers each."""
    na, nb = layout.names[a], layout.names[b]
    ja, jb = layout.joints[a], layout.joints[b]
    if not (len(na) > 1 and na[1:] == nb[1:] and {na[0], nb[0]} == {"L", "R"}
            and ja != jb and mirror_name(JOINT_NAMES[ja]) == JOINT_NAMES[jb]):
        return False
    return min((body & (layout.joints == ja)).sum(), (body & (layout.joints == jb)).sum()) > COUNTERPART_PARTNERS


def candidate_pairs(layout) -> List[tuple]:
    """[(a, b)] body markers on a parent and a child segment, nearer than PAIR_M in the
    template (the layout's offsets on the reference skeleton), and one marker's left and right
    on mirrored limb segments (legs and arms move apart, so each moves with its own side)."""
    sub = reference_subject(layout)
    n = len(sub.skeleton.offsets)
    _, P = forward_kinematics(np.tile(np.eye(3), (1, n, 1, 1)), sub.skeleton.offsets, np.zeros((1, 3)))
    M = P[0][layout.joints] + sub.marker_offsets
    is_body = np.array([p == "body" for p in layout.parts])
    body = np.flatnonzero(is_body)
    out = []
    for a in body:
        for b in body:
            ja, jb = layout.joints[a], layout.joints[b]
            adjacent = (PARENTS[ja] == jb or PARENTS[jb] == ja) and np.linalg.norm(M[a] - M[b]) < PAIR_M
            if b > a and (adjacent or _counterparts(layout, a, b, is_body)):
                out.append((a, b))
    return out


def _spreads(Y, i, j, x):
    """(spread of label i's distance to label x, of label j's) over the frames with all three,
    or None with fewer than MIN_FRAMES of them."""
    di = np.linalg.norm(Y[:, i] - Y[:, x], axis=-1)
    dj = np.linalg.norm(Y[:, j] - Y[:, x], axis=-1)
    ok = np.isfinite(di) & np.isfinite(dj)
    if ok.sum() < MIN_FRAMES:
        return None
    spread = lambda d: float(np.subtract(*np.percentile(d[ok], [HIGH, LOW])))
    return spread(di), spread(dj)


def pair_spreads(Y, layout, a: int, b: int):
    """[(as labelled, exchanged)] per partner: the spread of a's distance to each other body
    marker of a's segment and of b's to it, then b's segment's the other way round."""
    body = np.array([p == "body" for p in layout.parts])
    out = []
    for own, other in ((a, b), (b, a)):
        for x in np.flatnonzero(body & (layout.joints == layout.joints[own])):
            if x not in (a, b):
                got = _spreads(Y, own, other, x)
                if got is not None:
                    out.append(got)
    return out


def exchanged_is_steadier(spreads) -> bool:
    """Every partner sees the exchanged labels steadier, and all together by RATIO and GAIN_M
    (one partner that is itself mislabelled in part of the take then stops the swap)."""
    if len(spreads) < MIN_PARTNERS:
        return False
    own, exch = np.array(spreads).T
    return bool((exch < own).all() and exch.sum() < RATIO * own.sum() and own.sum() - exch.sum() > GAIN_M)


def _segment_kin(layout, a: int, b: int) -> bool:
    """a and b ride a parent and a child segment, or mirrored limb segments (no distance or
    partner count asked: the veto below only keeps labels as they are)."""
    ja, jb = layout.joints[a], layout.joints[b]
    return PARENTS[ja] == jb or PARENTS[jb] == ja or (ja != jb and mirror_name(JOINT_NAMES[ja]) == JOINT_NAMES[jb])


def contradicted_swaps(positions, labels, layout, pairs) -> np.ndarray:
    """bool [len(pairs)]: pairs (a, b) of segment kin whose labels as given move with their own
    segments, every testifying partner (>= 1) seeing them steadier than exchanged, by more than
    twice in all and by GAIN_M: evidence against another check's swapping them."""
    rows = sample_rows(positions.shape[0])
    Y = _by_label(positions[rows], labels[rows], layout.n_markers)
    out = np.zeros(len(pairs), bool)
    for k, (a, b) in enumerate(pairs):
        if _segment_kin(layout, a, b):
            spreads = pair_spreads(Y, layout, a, b)
            if spreads:
                own, exch = np.array(spreads).T
                out[k] = bool((own < exch).all() and exch.sum() > 2 * own.sum() and exch.sum() - own.sum() > GAIN_M)
    return out


def find_segment_swaps(positions, labels, layout, locked: Optional[np.ndarray] = None):
    """(perm [M], swaps): label pairs exchanged for the whole take (apply with
    take_check.apply_permutation), biggest gain first, each label in one swap at most;
    ``locked`` labels (the artist's) stay."""
    n = layout.n_markers
    rows = sample_rows(positions.shape[0])
    Y = _by_label(positions[rows], labels[rows], n)
    found = []
    for a, b in candidate_pairs(layout):
        if locked is not None and (locked[a] or locked[b]):
            continue
        spreads = pair_spreads(Y, layout, a, b)
        if exchanged_is_steadier(spreads):
            keep, swap = np.array(spreads).sum(0)
            found.append((keep - swap, a, b, keep, swap))
    perm = np.arange(n)
    swaps, taken = [], set()
    for gain, a, b, keep, swap in sorted(found, reverse=True):
        if a in taken or b in taken:
            continue
        taken |= {a, b}
        perm[a], perm[b] = b, a
        swaps.append(TakeSwap(layout.names[a], layout.names[b], agreement=round(1.0 - swap / keep, 3),
                              votes=0, kind="segment"))
    return perm, swaps
