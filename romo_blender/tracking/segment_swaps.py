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

from ..body.skeleton import JOINT_NAMES, PARENTS, mirror_name
from .take_check import TakeSwap, _by_label, _counterparts, sample_rows, template_for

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


def _segment_relation(layout, a: int, b: int) -> Optional[str]:
    """"adjacent" where a and b ride a parent and a child segment, "mirrored" where they ride a
    limb's left and right segments, else None."""
    ja, jb = layout.joints[a], layout.joints[b]
    if PARENTS[ja] == jb or PARENTS[jb] == ja:
        return "adjacent"
    return "mirrored" if ja != jb and mirror_name(JOINT_NAMES[ja]) == JOINT_NAMES[jb] else None


def candidate_pairs(layout) -> List[tuple]:
    """[(a, b)] body markers on a parent and a child segment, nearer than PAIR_M in the
    template (the layout's offsets on the reference skeleton), and one marker's left and right
    on mirrored limb segments (legs and arms move apart, so each moves with its own side) that
    hold more than COUNTERPART_PARTNERS body markers each."""
    D = template_for(layout, generated=False).distances
    body = np.array([p == "body" for p in layout.parts])
    on_segment = np.bincount(layout.joints[body], minlength=len(PARENTS))  # body markers per segment
    out = []
    for a in np.flatnonzero(body):
        for b in np.flatnonzero(body):
            if b <= a:
                continue
            kin = _segment_relation(layout, a, b)
            if kin == "adjacent" and D[a, b] < PAIR_M:
                out.append((a, b))
            elif (kin == "mirrored" and _counterparts(layout.names[a], layout.names[b])
                  and min(on_segment[layout.joints[a]], on_segment[layout.joints[b]]) > COUNTERPART_PARTNERS):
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


def exchanged_is_steadier(spreads, gain: float = GAIN_M) -> bool:
    """Every partner sees the exchanged labels steadier, and all together by RATIO and ``gain``
    metres (one partner that is itself mislabelled in part of the take then stops the swap)."""
    if len(spreads) < MIN_PARTNERS:
        return False
    own, exch = np.array(spreads).T
    return bool((exch < own).all() and exch.sum() < RATIO * own.sum() and own.sum() - exch.sum() > gain)


def contradicted_swaps(positions, labels, layout, pairs) -> np.ndarray:
    """bool [len(pairs)]: pairs (a, b) on adjacent or mirrored segments (no distance or partner
    count asked: this only keeps labels as they are) whose labels as given move with their own
    segments, every testifying partner (>= 1) seeing them steadier than exchanged, by more than
    twice in all and by GAIN_M: evidence against another check's swapping them."""
    rows = sample_rows(positions.shape[0])
    Y = _by_label(positions[rows], labels[rows], layout.n_markers)
    out = np.zeros(len(pairs), bool)
    for k, (a, b) in enumerate(pairs):
        if _segment_relation(layout, a, b):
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
