"""Whole-take label swaps, found against the layout's anatomy rather than the take's labels.

The rigid check (rigid_check.py) learns its marker pairs from the take's own labels, so a
label that is wrong for the whole take (a thigh marker placed low and labelled as the
knee, one left/right pair exchanged) teaches it the wrong partners and stays. This check
trusts only the layout: in the template subject (the layout's offsets on the reference
skeleton) every marker is nearer some markers than its swap partner is. For a candidate
pair A, B (neighbours on the body, or left/right counterparts) each reference marker x
votes whether the take agrees: is x nearer A than B, as in the template? Votes are the
template's distance difference (capped), only where it is clear (> ``margin``), and
count less the further x sits from A and B in the skeleton (limbs far away move about).
An ordering of distances survives what real labs change (a marker higher on the thigh,
wider waist markers, another subject's size), which a template distance does not; an
ordering votes only where generated subjects of every allowed placement keep it, and
generated poses mostly do (``order``, ``pose_order``). A pair whose agreement is below
-``threshold``, and below what generated takes with true labels reach (``swap_needs``), is
swapped for the whole take, the swap that mends the take most first, and the votes are
taken again.

Measured with true labels and one injected swap per take (thigh/knee, shin/ankle, the
two wrist markers, front/back waist, upper arm/elbow and every left/right pair of one
marker; 28 pairs, cmu41): see the README's take-level check paragraph. Only body markers
take part (pairs and votes).

The two ends of a wrist bar (the layout's ``wrist_bars``) mirror each other about the forearm,
so no distance in the standing template tells them apart. The elbow does: the forearm turns
less than 90 deg either way from thumb-up (pronation and supination), so whenever the elbow
bends, the thumb-side end lies on the inside of the bend, nearer the upper arm (``bar_side``).
Measured on every shared real take and 40 generated ones: the median of that side over the
bent frames is +0.27..+1.00 where the file names the bar as its own right side and walk do,
and -0.78 / -0.97 on the two files whose left bar is named the other way round.
"""

from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from ..body.skeleton import PARENTS
from ..body.subject import reference_subject, sample_subject

# Chosen on validation data only (synthetic seeds 2000-2002 and the five shared real
# cmu41 takes, each with every injected swap): restored 75 / 84 and 127 / 140, no clean
# take changed; threshold 0.3 changed clean takes, 0.5 restored fewer.
THRESHOLD = 0.4
MARGIN_M = 0.06  # template distance differences smaller than this do not vote
TIE_MARGIN_M = 0.02  # ... but between two swaps that mend the take alike, from this
CAP_M = 0.2  # nor does one vote count for more than this
HOP_WEIGHT = 2.0  # a vote counts 1 / (1 + HOP_WEIGHT * joints between x and the pair)
NEIGHBOUR_M = 0.35  # candidate pairs: markers this near in the template, or counterparts
MIN_VOTES = 5
# nor with less weight than this in all (half a near vote, or five from across the body:
# with a pair's near markers too variable to vote, a few far ones alone would decide);
# 0.1 lost the back waist L/R swaps on validation seeds 2000-2039, 0.05 none
MIN_WEIGHT = 0.05
# A vote counts only where the generated subjects (sizes, proportions, every placement the
# layout's [placement] allows) keep its ordering: sign agreement over them at least this
# (a lab's wrist bar slid up the forearm sits as near the forearm marker as the template's
# bar sits to the hand, and that ordering must not vote).
ORDER_AGREEMENT = 0.9
# ... and where generated frames keep it in this share (mean sign) of their poses: over a
# take with the elbows bent the wrist bar is nearer the chest than the forearm marker is
POSE_AGREEMENT = 0.5  # 0.7 lost the front/back waist and L/R shin swaps on validation
# A pair is swapped only where the take contradicts it more than any of CLEAN_TAKES generated
# takes with true labels does, by PAIR_MARGIN: a subject whose shank marker sits high with
# the feet together contradicts its own L/R shin labels by up to 0.87 (2-3 % of the takes)
CLEAN_TAKES = 100  # generated takes behind each pair's threshold (3-7 s, once per layout)
PAIR_MARGIN = 0.05  # 0.15 never swapped the L/R shin markers on validation seeds 2000-2039
POSE_TAKES = 40  # of them, those whose frames give the pose orderings
POSE_FRAMES = 240
POSE_STEP = 4  # of their frames, every POSE_STEP-th gives a pose
SUBJECTS = 300  # generated subjects behind the orderings, bar widths and absent check (0.3 s)
SUBJECT_SEED = 770000  # far from the training, validation and held-out seeds
SAMPLE_FRAMES = 600  # median distances from this many evenly spaced frames
MAX_SWAPS = 8
# Wrist bars: chosen on validation takes (synthetic seeds 2000-2019, four layouts, and the
# shared real takes; see the docstring): an end is swapped when the bar's median side is
# below -BAR_SIDE over at least BAR_FRAMES sampled frames bent by more than BAR_BEND_DEG.
BAR_SIDE = 0.2
BAR_FRAMES = 10
BAR_BEND_DEG = 30.0
BAR_MISS_M = 0.01  # a bar whose markers lie farther outside the generated distances is not one


@dataclass
class TakeSwap:
    """Two labels exchanged for the whole take (names of the layout's markers)."""

    a: str
    b: str
    agreement: float  # of the take with the template before the swap, -1..1
    votes: int
    # "swap"; "absent": b's points given to a, which no point carried (absent_labels.py),
    # agreement then the fit gained; "filled": unlabelled points given to a, which no point
    # carried while they moved (empty_labels.py), b empty, agreement minus the worst misfit (m);
    # "segment": each moves with the other's segment (segment_swaps.py), agreement the share of
    # the spread the exchange removes; "contested": a's holder did not move with a's segment, an
    # unlabelled trajectory did (contested_labels.py), b empty, agreement the share of the spread removed
    kind: str = "swap"
    frames: int = 0  # "filled" / "contested": the samples labelled

    def message(self) -> str:
        if self.kind == "filled":
            return (f"no point carried {self.a} in {self.frames} frames where an unlabelled trajectory keeps its "
                    f"distance to {self.a}'s segment partners: labelled {self.a} there")
        if self.kind == "contested":
            return (f"the points labelled {self.a} did not move with {self.a}'s segment in {self.frames} frames "
                    f"where an unlabelled trajectory did: labelled {self.a} there, its holder unlabelled")
        if self.kind == "segment":
            return (f"{self.a} and {self.b} move with each other's segment for the whole take "
                    f"(their distances to it {100 * self.agreement:.0f} % steadier exchanged): swapped")
        if self.kind == "absent":
            return f"{self.b}'s points fit {self.a}, which no point carried: relabelled {self.a}"
        return f"{self.a} and {self.b} look swapped for the whole take: swapped"


def check_messages(swaps) -> List[tuple]:
    """(kind, message) per swap or move the take-level checks made, the fills as one line: a
    sparse take (a file of another marker set) may fill dozens of labels a few frames each."""
    fills = [s for s in swaps if s.kind == "filled"]
    out = [(s.kind, s.message()) for s in swaps if s.kind != "filled"]
    if len(fills) == 1:
        out.append(("filled", fills[0].message()))
    elif fills:
        each = ", ".join(f"{s.a} {s.frames}" for s in fills)
        out.append(("filled", f"no point carried {len(fills)} labels in some frames where unlabelled trajectories "
                              f"keep their distances to the labels' segment partners: labelled there "
                              f"(label and frames: {each})"))
    return out


@dataclass
class TakeTemplate:
    names: List[str]
    distances: np.ndarray  # [M, M] template marker distances, metres
    hops: np.ndarray  # [M, M] joints between the markers' segments
    pairs: List[tuple]  # neighbours (a, b): near in the template, or left/right counterparts
    voters: np.ndarray  # bool [M]: markers whose distances vote (the body's)
    bars: List[tuple] = ()  # (thumb, little finger, elbow, upper arm) indices of each wrist bar
    # [M, M, M]: mean sign of d(x, a) - d(x, b) over the generated subjects at [a, b, x]
    # (body markers; 0 elsewhere); None: every template ordering votes
    order: Optional[np.ndarray] = None
    bar_ranges: List[list] = ()  # per bar [((i, j), low, high)] metres its markers keep, generated
    pose_order: Optional[np.ndarray] = None  # [M, M, M] as ``order``, over generated frames
    swap_pairs: List[tuple] = ()  # candidate swaps: pairs less the bars' ends
    # [len(swap_pairs)]: the contradiction each pair needs beyond the threshold (generated
    # clean takes'; None: the threshold alone)
    swap_needs: Optional[np.ndarray] = None


_SUBJECT_DISTANCES = {}  # layout.digest() -> [S, M, M]


def subject_distances(layout) -> np.ndarray:
    """[SUBJECTS, M, M] marker distances of generated subjects standing in the rest pose,
    drawn once per layout from SUBJECT_SEED (sticks off: a stick is one take's accident)."""
    key = layout.digest()
    if key not in _SUBJECT_DISTANCES:
        rng = np.random.default_rng(SUBJECT_SEED)
        joints = np.asarray(layout.joints)
        D = np.empty((SUBJECTS, len(joints), len(joints)), np.float32)
        for i in range(SUBJECTS):
            subject = sample_subject(layout, rng, stick_prob=0.0)
            X = subject.skeleton.rest_positions()[joints] + subject.marker_offsets
            D[i] = np.linalg.norm(X[:, None] - X[None], axis=-1)
        _SUBJECT_DISTANCES[key] = D
    return _SUBJECT_DISTANCES[key]


def _orderings(D: np.ndarray, body: np.ndarray) -> np.ndarray:
    """[M, M, M] mean over subjects of sign(D[x, a] - D[x, b]) at [a, b, x], body markers."""
    M = D.shape[1]
    out = np.zeros((M, M, M), np.float32)
    idx = np.flatnonzero(body)
    Db = D[:, idx][:, :, idx]  # [S, x, m]
    for i, a in enumerate(idx):
        diff = Db[:, :, i:i + 1] - Db  # [S, x, b]: d(x, a) - d(x, b)
        out[a, idx[:, None], idx[None]] = np.sign(diff).mean(0).T  # -> [b, x]
    return out


def generated_takes(layout) -> list:
    """[(distances [F, M, M] in every POSE_STEP-th frame, or None past POSE_TAKES; median
    distances [M, M])] of CLEAN_TAKES generated takes (their own subjects, placements and
    motion; truth labels; NaN where a marker is hidden), seeds from SUBJECT_SEED."""
    from ..synth.takes import generate_take
    M = layout.n_markers
    out = []
    for i in range(CLEAN_TAKES):
        take = generate_take(layout, n_frames=POSE_FRAMES, seed=SUBJECT_SEED + i, hands=False)
        truth = np.asarray(take.truth["point_marker"])
        positions = np.asarray(take.capture.positions, np.float32)
        median = _median_distances(positions, np.where(truth >= 0, truth, -1), M)
        frames = None
        if i < POSE_TAKES:
            X = _by_label(positions[::POSE_STEP], truth[::POSE_STEP], M)
            frames = np.linalg.norm(X[:, :, None] - X[:, None], axis=-1)
        out.append((frames, median))
    return out


def _joint_hops(n_joints: int) -> np.ndarray:
    adj = [[] for _ in range(n_joints)]
    for j, p in enumerate(PARENTS):
        if p >= 0:
            adj[j].append(p)
            adj[p].append(j)
    hops = np.full((n_joints, n_joints), n_joints, np.int64)
    for s in range(n_joints):
        hops[s, s] = 0
        queue = [s]
        while queue:
            u = queue.pop(0)
            for v in adj[u]:
                if hops[s, v] > hops[s, u] + 1:
                    hops[s, v] = hops[s, u] + 1
                    queue.append(v)
    return hops


def _counterparts(a: str, b: str) -> bool:
    return len(a) > 1 and a[1:] == b[1:] and {a[0], b[0]} == {"L", "R"}


def take_template(layout, generated: bool = True) -> TakeTemplate:
    """The layout's markers on its reference subject, standing in the rest pose; with
    ``generated``, the orderings, bar widths and swap candidates generated subjects and takes
    allow (2-4 s; the absent check needs none of it)."""
    subject = reference_subject(layout)
    rest = subject.skeleton.rest_positions()
    joints = np.asarray(layout.joints)
    X = rest[joints] + subject.marker_offsets
    D = np.linalg.norm(X[:, None] - X[None], axis=-1)
    hops = _joint_hops(len(PARENTS))[np.ix_(joints, joints)]
    names = list(layout.names)
    # Body markers only: fingers bend through their whole range in a take, so no distance
    # ordering of hand markers holds (with them, production hand F1 fell 99.82 -> 98.84).
    body = np.array([p == "body" for p in layout.parts])
    pairs = [(a, b) for a in range(len(names)) for b in range(a + 1, len(names))
             if body[a] and body[b] and (D[a, b] < NEIGHBOUR_M or _counterparts(names[a], names[b]))]
    bars = [tuple(names.index(n) for n in bar) for bar in layout.wrist_bars]
    ends = {frozenset(bar[:2]) for bar in bars}  # told apart by bar_side, not by distances
    template = TakeTemplate(names, D, hops, pairs, body, bars,
                            swap_pairs=[p for p in pairs if frozenset(p) not in ends])
    if generated:
        subjects = subject_distances(layout)
        template.order = _orderings(subjects, body)
        takes = generated_takes(layout)
        frames = np.concatenate([f for f, _ in takes if f is not None])
        template.bar_ranges = [_bar_ranges(frames, bar) for bar in bars]
        template.pose_order = _orderings(np.nan_to_num(frames, nan=0.0), body)  # hidden: 0
        template.swap_needs = _pair_needs(template, [m for _, m in takes])
    return template


def _bar_ranges(frames: np.ndarray, bar: tuple) -> list:
    """[((i, j), low, high)]: metres between a bar's two ends, each end and the elbow marker,
    and the elbow and upper-arm markers over generated frames (0.5-99.5 %)."""
    thumb, little, elbow, upper = bar
    out = []
    # either end to the elbow over both ends' distances: a bar named the other way round must
    # pass as one
    for (i, j), d in (((thumb, little), frames[:, thumb, little]),
                      ((thumb, elbow), frames[:, [thumb, little], elbow]),
                      ((little, elbow), frames[:, [thumb, little], elbow]),
                      ((elbow, upper), frames[:, elbow, upper])):
        lo, hi = np.nanpercentile(d, (0.5, 99.5)) if np.isfinite(d).any() else (0.0, np.inf)
        out.append(((i, j), float(lo), float(hi)))
    return out


def _pair_needs(template: TakeTemplate, medians: list) -> np.ndarray:
    """[len(swap_pairs)]: PAIR_MARGIN beyond the most any generated take with true labels
    contradicts each pair (0 for pairs none contradicts)."""
    if not template.swap_pairs:
        return np.zeros(0)
    A = np.array([a for a, _ in template.swap_pairs])
    B = np.array([b for _, b in template.swap_pairs])
    worst = np.zeros(len(A))
    for median in medians:
        worst = np.maximum(worst, np.nan_to_num(-agreements(median, template, A, B)[0], nan=0.0))
    return np.where(worst > 0, worst + PAIR_MARGIN, 0.0)


_TEMPLATES = {}  # (layout.digest(), generated) -> TakeTemplate, built once


def template_for(layout, generated: bool = True) -> TakeTemplate:
    """``take_template(layout, generated)``, built once per layout."""
    key = (layout.digest(), generated)
    if key not in _TEMPLATES:
        _TEMPLATES[key] = take_template(layout, generated)
    return _TEMPLATES[key]


def sample_rows(n_frames: int) -> np.ndarray:
    """The SAMPLE_FRAMES evenly spaced frames the take-level checks read (all of a short take)."""
    return np.unique(np.linspace(0, n_frames - 1, min(n_frames, SAMPLE_FRAMES)).astype(int))


def _by_label(positions, labels, n_markers) -> np.ndarray:
    """[T, M, 3] float32: each label's point per frame (NaN where no point carries it)."""
    Y = np.full((labels.shape[0], n_markers, 3), np.nan, np.float32)
    r, c = np.nonzero((labels >= 0) & (labels < n_markers))
    Y[r, labels[r, c]] = positions[r, c]
    return Y


def _median_distances(positions, labels, n_markers) -> np.ndarray:
    """[M, M] median distance between the points of two labels over sampled frames."""
    rows = sample_rows(positions.shape[0])
    Y = _by_label(positions[rows], labels[rows], n_markers)
    i, j = np.triu_indices(n_markers, 1)  # each pair once: the matrix is symmetric
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(Y[:, i] - Y[:, j], axis=-1).T  # [pairs, frames], contiguous per pair
    med = np.full((n_markers, n_markers), np.nan, np.float32)
    med[i, j] = med[j, i] = nanmedian_rows(d)
    np.fill_diagonal(med, 0.0)
    return med


def nanmedian_rows(d: np.ndarray) -> np.ndarray:
    """np.nanmedian over each row by one sort (NaN sorts last), without its all-NaN warnings."""
    n = np.isfinite(d).sum(1)
    s = np.sort(d, axis=1)
    if s.shape[1] == 0:
        return np.full(len(d), np.nan, np.float32)
    lo = np.take_along_axis(s, np.maximum((n - 1) // 2, 0)[:, None], 1)[:, 0]
    hi = np.take_along_axis(s, np.minimum(n // 2, s.shape[1] - 1)[:, None], 1)[:, 0]
    return np.where(n > 0, (lo + hi) / 2, np.nan)


def agreement(median: np.ndarray, template: TakeTemplate, a: int, b: int):
    """(agreement -1..1, votes) of the take's distance ordering with the template's for
    labels a and b; agreement None with fewer than MIN_VOTES votes."""
    g, n = agreements(median, template, np.array([a]), np.array([b]))
    return (None if np.isnan(g[0]) else float(g[0])), int(n[0])


def _votes(median, template: TakeTemplate, a: np.ndarray, b: np.ndarray, margin: float):
    """(template sign [K, M], take sign [K, M], vote weight [K, M], 0 where x does not vote)
    of pairs a, b: x votes where the template's distance difference passes ``margin`` and
    the generated subjects and poses keep its ordering."""
    dt = template.distances[a] - template.distances[b]  # [K, M]; > 0: x is nearer b in the template
    do = median[a] - median[b]
    ok = (np.abs(dt) > margin) & np.isfinite(do) & template.voters[None]
    if template.order is not None:  # only orderings the placements keep (same sign as dt)
        ok &= np.sign(dt) * template.order[a, b] >= ORDER_AGREEMENT
    if template.pose_order is not None:
        ok &= np.sign(dt) * template.pose_order[a, b] >= POSE_AGREEMENT
    k = np.arange(len(a))
    ok[k, a] = False
    ok[k, b] = False
    hops = np.minimum(template.hops[a], template.hops[b])
    w = np.where(ok, np.minimum(np.abs(dt), CAP_M) / (1.0 + HOP_WEIGHT * hops), 0.0)
    return np.sign(dt), np.sign(np.nan_to_num(do)), w


def agreements(median, template: TakeTemplate, a: np.ndarray, b: np.ndarray):
    """``agreement`` of many pairs at once: (agreement [K], NaN under MIN_VOTES or MIN_WEIGHT;
    votes [K])."""
    st, so, w = _votes(median, template, a, b, MARGIN_M)
    votes = (w > 0).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.sum(w * st * so, 1) / w.sum(1)
    return np.where((votes >= MIN_VOTES) & (w.sum(1) >= MIN_WEIGHT), g, np.nan), votes


def _against(median, template: TakeTemplate, a: np.ndarray, b: np.ndarray) -> float:
    """The weight of all votes the take contradicts, over pairs a, b: where two labelings
    contradict no pair (both sides' front and back waist swapped agree among themselves,
    the pelvis turned round), the far markers that still disagree tell them apart."""
    st, so, w = _votes(median, template, a, b, TIE_MARGIN_M)
    return float(np.sum(np.where(st != so, w, 0.0)))


def template_fit(d: np.ndarray, template: TakeTemplate, as_label: int) -> float:
    """Mean |log ratio| of one label's points' median distances ``d`` [M] (NaN absent) to
    the template subject's distances from ``as_label``, the take's size factored out (the
    median ratio), over the body labels present; inf with none."""
    ok = template.voters & np.isfinite(d) & (d > 0) & (template.distances[as_label] > 0)
    if not ok.any():
        return float("inf")
    r = np.log(d[ok] / template.distances[as_label, ok])
    return float(np.mean(np.abs(r - np.median(r))))


def bar_side(positions, labels, bar, rows) -> tuple:
    """(median side, bent frames) of one wrist bar over the sampled ``rows``: the unit vector
    from the little-finger end to the thumb end, against the direction from the forearm's
    line to the upper-arm marker, in frames where the elbow bends by BAR_BEND_DEG or more
    (+1: the thumb end inside the bend, as every forearm turn within 90 deg of thumb-up
    keeps it). NaN with fewer than BAR_FRAMES such frames."""
    X = _by_label(positions[rows], labels[rows], max(bar) + 1).astype(np.float64)
    thumb, little, elbow, upper = (X[:, m] for m in bar)
    with np.errstate(invalid="ignore", divide="ignore"):
        fore = (thumb + little) / 2 - elbow
        fore /= np.linalg.norm(fore, axis=1, keepdims=True)
        up = upper - elbow
        cos = np.einsum("ti,ti->t", up, fore) / np.linalg.norm(up, axis=1)
        inside = up - fore * np.einsum("ti,ti->t", up, fore)[:, None]
        inside /= np.linalg.norm(inside, axis=1, keepdims=True)
        across = thumb - little
        across /= np.linalg.norm(across, axis=1, keepdims=True)
        side = np.einsum("ti,ti->t", across, inside)
    # the bend is 180 deg less the angle at the elbow between upper arm and forearm
    bent = np.isfinite(side) & (cos > np.cos(np.radians(180.0 - BAR_BEND_DEG)))
    n = int(bent.sum())
    return (float(np.median(side[bent])) if n >= BAR_FRAMES else np.nan), n


def _bar_swaps(positions, labels, median, perm, template: TakeTemplate, movable) -> list:
    """Wrist bars whose thumb end lies outside the elbow's bend: swapped in ``perm``
    (``median``: the take's median distances under its own labels). A bar whose markers lie
    apart as no generated arm's do (an end or the elbow labelled on the other arm, an end on
    the hand) is left to the distance orderings."""
    if not template.bars:
        return []
    rows = sample_rows(labels.shape[0])
    now = apply_permutation(labels, perm)
    median = median[np.ix_(perm, perm)]
    swaps = []
    for bar, ranges in zip(template.bars, template.bar_ranges):
        thumb, little = bar[:2]
        if not (movable[thumb] and movable[little]):
            continue
        if not all(low - BAR_MISS_M <= median[i, j] <= high + BAR_MISS_M for (i, j), low, high in ranges):
            continue
        side, n = bar_side(positions, now, bar, rows)
        if side < -BAR_SIDE:
            perm[thumb], perm[little] = perm[little], perm[thumb]
            swaps.append(TakeSwap(template.names[thumb], template.names[little], round(side, 3), n))
    return swaps


def _contradiction(g: np.ndarray) -> float:
    """How much the take contradicts the template over all candidate pairs."""
    return float(np.nansum(np.maximum(-g, 0.0)))


def find_take_swaps(positions, labels, template: TakeTemplate, threshold: float = THRESHOLD,
                    locked: Optional[np.ndarray] = None, kept: Optional[np.ndarray] = None):
    """(permutation [M]: label a's points are those labelled perm[a], swaps made).

    positions [T, P, 3] NaN absent; labels [T, P] layout index, -1 none. ``locked``: bool
    [M], labels the artist fixed somewhere in the take, never swapped; ``kept``: bool per
    ``template.swap_pairs``, pairs other evidence says are right (never swapped). Of the pairs
    contradicted by more than ``threshold``, the swap made is the one that lowers the
    take's contradiction over all candidate pairs the most (a left/right ankle swap also
    contradicts ankle/heel, whose swap would leave the rest wrong)."""
    M = len(template.names)
    positions, labels = np.asarray(positions, np.float32), np.asarray(labels)
    median = _median_distances(positions, labels, M)
    perm = np.arange(M)
    free = np.ones(M, bool) if locked is None else ~np.asarray(locked, bool)
    # the bars first (a swapped bar contradicts its ends' orderings with the hand marker,
    # whose swap would be wrong), and again after the swaps, which may mend a bar's ends
    swaps = _bar_swaps(positions, labels, median, perm, template, free)
    if not template.swap_pairs:
        return perm, swaps
    A = np.array([a for a, _ in template.swap_pairs])
    B = np.array([b for _, b in template.swap_pairs])
    movable = free[A] & free[B] & (True if kept is None else ~np.asarray(kept, bool))
    needs = np.full(len(A), threshold) if template.swap_needs is None else \
        np.maximum(template.swap_needs, threshold)
    done = np.zeros(len(A), bool)
    for _ in range(MAX_SWAPS):
        med = median[np.ix_(perm, perm)]
        g, votes = agreements(med, template, A, B)
        now = _contradiction(g)
        best = None
        for k in np.flatnonzero((g < -needs) & movable & ~done):
            trial = perm.copy()
            trial[A[k]], trial[B[k]] = trial[B[k]], trial[A[k]]
            swapped = median[np.ix_(trial, trial)]
            after = round(_contradiction(agreements(swapped, template, A, B)[0]), 6)
            if after < now:  # equal gains: the swap leaving fewer votes contradicted
                key = (after, _against(swapped, template, A, B))
                if best is None or key < best[:2]:
                    best = (*key, k)
        if best is None:
            break
        k = best[2]
        a, b = A[k], B[k]
        perm[a], perm[b] = perm[b], perm[a]
        done[k] = True
        swaps.append(TakeSwap(template.names[a], template.names[b], round(float(g[k]), 3), int(votes[k])))
    swaps += _bar_swaps(positions, labels, median, perm, template, free)
    return perm, swaps


def apply_permutation(labels: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """Labels with each label a given to the points that held perm[a]."""
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    labels = np.asarray(labels)
    out = labels.copy()
    known = (labels >= 0) & (labels < len(perm))
    out[known] = inverse[labels[known]]
    return out
