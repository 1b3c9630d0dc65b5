"""Labels no point carries for the whole take, given to the present points that are theirs.

A reduced marker set (a lab's Plug-in Gait without the thigh and shank markers) leaves
some labels empty for the whole take, and the networks, trained mostly on full sets, can
put a present marker under a missing neighbour's label: with RTIB absent, the RKNE point
was labelled RTIB in every frame of a shared running take and RKNE stayed empty. The
rigid check learns from those labels and the take check (take_check.py) compares two
labels' distance orderings, which needs both labels present, so neither sees it.

The check trusts the generator's subjects, not one template distance: labs put a shank
marker anywhere along the bone, so one subject's RTIB-RANK distance says little. Over
many generated subjects (``body.subject.sample_subject``: sizes, proportions, every lab
placement the layout's [placement] allows) each pair of markers on one segment, which
keeps its distance in any pose, gets the range of distances those subjects show.

Label b's points go to an empty neighbouring label a (near in the template, or b's
left/right counterpart) where
- b is carried in at least STEADY_SHARE of the frames, and so is every partner that
  testifies (a label the networks gave a few frames is no witness);
- their median distances to b's segment partners fall outside those ranges by more than
  ``margin`` (mean metres; less than FAR_M: farther, they are a ghost, not a marker);
- they fall within OK_MISS of a's ranges, or a has no partner present to say;
- their distances to every body label fit a's place in the template subject better than
  b's (size factored out: a wrong partner label cannot make a heel marker a toe marker).
Of several such a, the one whose place fits best. On a full-set take no label is empty
and the check does nothing, which is why it is on by default where the take check is not.
"""

from typing import List, Optional

import numpy as np

from .rigid_check import held_share
from . import pair_range_table
from .take_check import TakeSwap, TakeTemplate, _median_distances, sample_rows, template_fit

# Chosen on validation takes (synthetic seeds 2000-2019 with whole-take reduced sets, the
# clean ones unchanged): see the README's take-level checks paragraph.
MARGIN = 0.06  # metres outside its ranges (mean) that make a label's points implausible
OK_MISS = 0.02  # the points must fit the empty label this well (where it has partners)
FAR_M = 0.3  # points this far outside are a ghost under a label, not a neighbour's marker
EMPTY_SHARE = 0.01  # a label carried in fewer sampled frames than this is empty
STEADY_SHARE = 0.5  # labels carried in at least this share of the frames move and witness
MAX_MOVES = 8


class PairRanges:
    """The layout's same-segment marker pairs and the distances its generated subjects show."""

    def __init__(self, layout):
        self._layout = layout
        joints = np.asarray(layout.joints)
        body = np.array([p == "body" for p in layout.parts])
        same = joints[:, None] == joints[None]
        self.rigid = same & body[:, None] & body[None] & ~np.eye(len(joints), dtype=bool)
        self._range = None

    def _ranges(self):
        # read (or, for a layout without a stored table, drawn) only when a take asks
        if self._range is None:
            self._range = pair_range_table.ranges(self._layout)
        return self._range

    @property
    def lo(self) -> np.ndarray:
        return self._ranges()[0]

    @property
    def hi(self) -> np.ndarray:
        return self._ranges()[1]

    def misfit(self, d: np.ndarray, as_label: int) -> tuple:
        """(mean metres outside the ranges of ``as_label``'s segment partners, partners):
        ``d`` [M] one label's points' median distances to every label (NaN absent). Metres,
        not ratios: a shank marker may sit 3 cm from the ankle marker, and 1 cm nearer than
        any generated subject is no evidence."""
        ok = self.rigid[as_label] & np.isfinite(d)
        if not ok.any():
            return np.nan, 0
        lo, hi, x = self.lo[as_label, ok], self.hi[as_label, ok], d[ok]
        return float(np.mean(np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0))), int(ok.sum())


_RANGES = {}  # layout.digest() -> PairRanges


def ranges_for(layout) -> PairRanges:
    key = layout.digest()
    if key not in _RANGES:
        _RANGES[key] = PairRanges(layout)
    return _RANGES[key]


def find_absent_moves(positions, labels, template: TakeTemplate, ranges,
                      margin: float = MARGIN, locked: Optional[np.ndarray] = None):
    """(permutation [M]: label a's points are those labelled perm[a], moves made).

    positions [T, P, 3] NaN absent; labels [T, P] layout index, -1 none; ``ranges`` PairRanges
    (its distances are drawn only when first read); ``locked`` bool [M] labels the artist fixed, never moved. Candidates: an empty body label a and a present one
    b near it in the template (``template.pairs``, counterparts included). The best move is
    made, then the candidates are scored again (b is empty now and may take another label's
    points)."""
    M = len(template.names)
    labels = np.asarray(labels)
    rows = sample_rows(labels.shape[0])
    carried = held_share(labels[rows], M)  # over the frames the median distances sample
    perm = np.arange(M)
    moves: List[TakeSwap] = []
    if not (template.voters & (carried < EMPTY_SHARE)).any():  # a full set: nothing to do
        return perm, moves
    median = _median_distances(np.asarray(positions, np.float32), labels, M)
    pairs = [(a, b) for a, b in template.pairs] + [(b, a) for a, b in template.pairs]
    for _ in range(MAX_MOVES):
        med = median[np.ix_(perm, perm)]
        have = carried[perm] >= EMPTY_SHARE
        steady = carried[perm] >= STEADY_SHARE
        best = None  # (misfit as a, template fit as a, a, b, gain, partners)
        for a, b in pairs:
            if have[a] or not steady[b] or (locked is not None and (locked[a] or locked[b])):
                continue
            d = np.where(steady, med[b], np.nan)  # a label seen in few frames is no witness
            d[[a, b]] = np.nan
            as_b, votes_b = ranges.misfit(d, b)
            if not margin < as_b < FAR_M:  # plausible as b (or nothing to say), or no marker at all
                continue
            as_a, votes_a = ranges.misfit(d, a)
            as_a = 0.0 if votes_a == 0 else as_a
            if as_a > OK_MISS:
                continue
            fit_a = template_fit(d, template, a)
            if not fit_a < template_fit(d, template, b):  # the whole body must agree: a's place fits better
                continue
            key = (round(as_a, 3), fit_a, a, b, as_b - as_a, votes_b)
            if best is None or key[:2] < best[:2]:
                best = key
        if best is None:
            break
        _, _, a, b, gain, votes = best
        perm[a], perm[b] = perm[b], perm[a]
        moves.append(TakeSwap(template.names[a], template.names[b], round(float(gain), 3), votes, "absent"))
    return perm, moves
