"""Label check against the take's rigid marker pairs.

Markers on one segment (and some across a joint, e.g. outer wrist to outer hand)
keep their distance over a take to within millimetres. The labelling networks
see one frame at a time and are least sure at the body / hand border: a hand
marker that the segmentation gave to a hand labeller has no body label to take
and goes null, or a wrist point takes the hand's label and leaves the wrist
empty. Checked against the distances the take itself shows, such errors are
plain: the point is centimetres off every partner's distance.

The pass, per frame, over the labelled result:
1. rigid pairs: labels whose distance varies by at most ``max_spread`` (median
   absolute deviation) over the labelled frames, closer than ``max_distance``;
2. a labelled sample whose upper-median miss of its present partners' distances exceeds
   ``release`` (with at least ``min_partners`` present) is released: its point
   and label are open again; unreleased samples are sure;
3. open points (released and null ones) and open labels (released and missing
   ones) of a frame are matched greedily by their cost, the median miss against
   the sure partners present (at least ``min_partners``; with fewer, against
   the current labels but the point's own), where it is below
   ``accept``; a released sample left unmatched gets its label back if that is
   still free, and so does one only just off its label (under MARGINAL x
   ``release``) that took another label while leaving its own to nobody. Locked
   samples (user fixes) are never released or moved. Samples of a rare label (held
   in under RARE_SHARE of the frames) are released too, take an open label they fit
   within ``release``, and a rare label takes no open point: its pairs were learned
   from those samples alone.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..errors import RomoError
from ..parallel import map_threads
from .graph import greedy_matching

MEDIAN_THREADS = 2  # _column_medians' halves side by side
PASS_THREADS = 2  # a pass's halves side by side: of the candidate pairs, then of the take's frames
_MIN_SPLIT = 256  # frames per half below which a take is mended in one piece
_MIN_PAIR_SPLIT = 512  # candidate pairs below which they are screened in one piece (33 labels)
_STAT_FRAMES = 1000  # frames sampled for the pair statistics (every 0.6 s of a 10-minute take)
_CHUNK = 4096  # frames per block of candidate costs
MAX_PARTNERS = 12  # the steadiest partners of a label: more cost time and add little
MARGINAL = 1.5  # a miss under this many times ``release`` is weak evidence against a label
# A label held in fewer frames than this share learned its pairs from its own few samples,
# which therefore cannot contradict them: those samples are open to the other labels' pairs
# (a shared running take's right elbow labelled as the absent upper-arm marker for its last
# 22 frames, the elbow label empty there).
RARE_SHARE = 0.05


@dataclass
class RigidParams:
    max_spread: float = 0.003  # m: median absolute deviation of a pair's distance
    max_distance: float = 0.35  # m: farther pairs say little about a point's place
    min_frames: int = 20  # frames both labels must share for a pair to count
    release: float = 0.01  # m: a sample whose median miss is larger is released
    accept: float = 0.004  # m: the largest cost at which an open point takes an open label
    min_partners: int = 2
    passes: int = 2  # the second mends more (held-out grab hand F1 98.49 -> 98.63)

    def check(self):
        for name in ("max_spread", "max_distance", "release", "accept"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise RomoError(f"rigid check: {name} must be a positive distance in metres, got {v!r}")
        if self.min_frames < 1 or self.min_partners < 1 or self.passes < 1:
            raise RomoError("rigid check: min_frames, min_partners and passes must be at least 1")


def label_positions(positions: np.ndarray, labels: np.ndarray, n_labels: int) -> np.ndarray:
    """Positions per label, float32 [T, N, 3], NaN where the label is not in the frame."""
    T = labels.shape[0]
    X = np.full((T, n_labels, 3), np.nan, np.float32)
    t, p = np.nonzero(labels >= 0)
    X[t, labels[t, p]] = positions[t, p]
    return X


def _column_medians(d: np.ndarray) -> np.ndarray:
    """Median of each column's finite values (nanmedian is far slower); halves of the
    columns on two threads (the partition releases the GIL)."""
    if MEDIAN_THREADS < 2 or d.shape[1] < 2 or d.size < (1 << 16):
        return _medians(d)
    half = (d.shape[1] + 1) // 2
    return np.concatenate(map_threads(_medians, (d[:, :half], d[:, half:]), MEDIAN_THREADS))


def _medians(d: np.ndarray) -> np.ndarray:
    """The two middle finite values of each column, found by one np.partition of the columns
    as contiguous rows at every middle index the columns need (a few dozen distinct counts
    of finite values in a take): the same values a full sort gives, ~1.8x faster."""
    count = np.isfinite(d).sum(0)
    rows = np.where(np.isnan(d.T), np.inf, d.T)  # NaN as +inf: after every finite value
    lo_i, hi_i = np.maximum(count - 1, 0) // 2, np.maximum(count, 1) // 2
    part = np.partition(rows, np.unique(np.concatenate([lo_i, hi_i])), axis=1)
    lo = np.take_along_axis(part, lo_i[:, None], 1)[:, 0]
    hi = np.take_along_axis(part, hi_i[:, None], 1)[:, 0]
    return np.where(count > 0, 0.5 * (lo + np.where(count > 1, hi, lo)), np.nan)


def pair_distances(X: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|X[:, a] - X[:, b]| [T, pairs] for X [T, N, 3], the same floats as np.linalg.norm
    (x^2 + y^2 + z^2 in that order), a coordinate at a time: gathering single values from
    [T, N] planes is ~8x faster than gathering 3-vectors from [T, N, 3]."""
    planes = np.ascontiguousarray(np.moveaxis(X, 2, 0))
    d2 = None
    for k in range(3):
        dk = planes[k].take(a, axis=1) - planes[k].take(b, axis=1)
        dk *= dk
        d2 = dk if d2 is None else d2 + dk
    return np.sqrt(d2)


def _may_be_near(d: np.ndarray, count: np.ndarray, max_distance: float) -> np.ndarray:
    """[pairs] bool: columns whose median can lie within ``max_distance``. Such a median's
    lower middle value lies within it too, so more than (count - 1) // 2 of the column's
    values do: the other pairs cannot be kept and skip the medians (most pairs of a body are
    farther apart: the same pairs and values, the pair statistics ~3x faster)."""
    return (d <= max_distance).sum(0) > (count - 1) // 2


def _candidate_pairs(S: np.ndarray, a: np.ndarray, b: np.ndarray, params: RigidParams):
    """(a, b, distances [frames, pairs]) of the pairs (a, b) of the sampled frames S that
    share enough frames and may lie within max_distance (_may_be_near)."""
    d = pair_distances(S, a, b)  # [frames, pairs], NaN where one is missing
    count = np.isfinite(d).sum(0)
    enough = (count >= min(params.min_frames, len(S))) & _may_be_near(d, count, params.max_distance)
    return a[enough], b[enough], d[:, enough]


def rigid_pairs(X: np.ndarray, params: RigidParams) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, distance, spread) of the rigid label pairs, a < b."""
    T, N = X.shape[:2]
    S = X[np.unique(np.linspace(0, T - 1, min(T, _STAT_FRAMES)).astype(np.int64))]
    a, b = np.triu_indices(N, 1)
    halves = [slice(0, len(a) // 2), slice(len(a) // 2, len(a))] if len(a) >= _MIN_PAIR_SPLIT else [slice(None)]
    a, b, d = (np.concatenate(v, axis=-1) for v in zip(*map_threads(
        lambda h: _candidate_pairs(S, a[h], b[h], params), halves, PASS_THREADS)))
    med = _column_medians(d)
    spread = _column_medians(np.abs(d - med))
    keep = (spread <= params.max_spread) & (med <= params.max_distance)
    return a[keep], b[keep], med[keep].astype(np.float32), spread[keep].astype(np.float32)


def _upper_median(miss: np.ndarray, min_partners: int) -> np.ndarray:
    """Upper median of the finite misses along the last axis (of two, the larger: one
    partner agreeing by chance does not clear a point); NaN with fewer than
    ``min_partners`` finite ones. np.sort puts NaN last."""
    count = np.isfinite(miss).sum(-1)
    srt = np.sort(miss, axis=-1)
    mid = np.take_along_axis(srt, np.minimum(count // 2, miss.shape[-1] - 1)[..., None], -1)[..., 0]
    return np.where(count >= min_partners, mid, np.nan)


def _median_miss(x: np.ndarray, partners: np.ndarray, dist: np.ndarray, min_partners: int) -> np.ndarray:
    """Upper median |distance to partner - rigid distance| per row.
    x [n, 3], partners [n, k, 3] (NaN absent), dist [n, k] (NaN padded)."""
    return _upper_median(np.abs(np.linalg.norm(partners - x[:, None], axis=2) - dist), min_partners)


def _partner_table(a, b, d, spread, N):
    """Each label's steadiest partners (at most MAX_PARTNERS) as padded [N, k] tables:
    partner label (0 where padded), pair index (len(a) where padded), distance (NaN)."""
    lab = np.r_[a, b]
    other = np.r_[b, a]
    pair = np.r_[np.arange(len(a)), np.arange(len(a))]
    o = np.lexsort((np.r_[spread, spread], lab))  # by label, steadiest first
    lab, other, pair = lab[o], other[o], pair[o]
    starts = np.searchsorted(lab, np.arange(N + 1))
    slot = np.arange(len(lab)) - starts[lab]
    use = slot < MAX_PARTNERS
    k = max(1, min(MAX_PARTNERS, int(np.diff(starts).max(initial=0))))
    idx = np.zeros((N, k), np.int64)
    pid = np.full((N, k), len(a), np.int64)
    dist = np.full((N, k), np.nan, np.float32)
    idx[lab[use], slot[use]] = other[use]
    pid[lab[use], slot[use]] = pair[use]
    dist[lab[use], slot[use]] = d[pair[use]]
    return idx, pid, dist


def _partner_miss(X, a, b, d, pid, min_partners):
    """Per labelled sample the upper median miss over its present partners (NaN with
    fewer than ``min_partners`` present), float32 [T, N]: each pair's distance once."""
    T, N = X.shape[:2]
    out = np.empty((T, N), np.float32)
    for s in range(0, T, _CHUNK):
        blk = X[s:s + _CHUNK]  # [t, N, 3]
        miss = np.abs(pair_distances(blk, a, b) - d)
        miss = np.concatenate([miss, np.full((len(blk), 1), np.nan, np.float32)], axis=1)  # pad column
        out[s:s + len(blk)] = _upper_median(miss[:, pid], min_partners)
    return out


def open_pairs(point_open: np.ndarray, label_open: np.ndarray, s: int, e: int):
    """Every open point of each frame s..e-1 against every open label of it: (frame, point,
    label) int arrays, frame-major. point_open [T, P], label_open [T, N] bool."""
    ot, op = np.nonzero(point_open[s:e])
    ot += s
    lt, ll = np.nonzero(label_open[s:e])
    lt += s
    if len(ot) == 0 or len(lt) == 0:
        return (np.zeros(0, np.int64),) * 3
    pf = np.searchsorted(ot, np.arange(s, e + 1))
    n_pts = np.diff(pf)[lt - s]  # open points in each open label's frame
    # label slot j pairs with points pf[t]..pf[t+1] of its frame
    rep = np.repeat(np.arange(len(lt)), n_pts)
    first = np.repeat(pf[lt - s], n_pts)
    within = np.arange(len(rep)) - np.repeat(np.cumsum(n_pts) - n_pts, n_pts)
    pi = first + within
    return ot[pi], op[pi], ll[rep]


def match_open(t: np.ndarray, p: np.ndarray, lab: np.ndarray, cost: np.ndarray, P: int, N: int) -> np.ndarray:
    """Greedy matching of candidate (frame t, point p, label lab) edges, cheapest first, each
    point and each label once per frame: bool mask of the accepted candidates."""
    if len(t) == 0:
        return np.zeros(0, bool)
    left, li = np.unique(t.astype(np.int64) * P + p, return_inverse=True)
    right, ri = np.unique(t.astype(np.int64) * N + lab, return_inverse=True)
    rank = np.empty(len(cost), np.int64)
    rank[np.argsort(cost, kind="stable")] = np.arange(len(cost))
    return greedy_matching(li, ri, rank, len(left), len(right))


def taken_labels(labels, T, N):
    """bool [T, N + 1]: which labels some point holds in each frame."""
    taken = np.zeros((T, N + 1), bool)
    t, p = np.nonzero(labels >= 0)
    taken[t, labels[t, p]] = True
    return taken


def held_share(labels: np.ndarray, n_labels: int) -> np.ndarray:
    """float [n_labels]: the share of frames in which some point holds each label."""
    T = labels.shape[0]
    return taken_labels(labels, T, n_labels)[:, :n_labels].mean(0) if T else np.zeros(n_labels)


def rigid_relabel(positions: np.ndarray, labels: np.ndarray, n_labels: int,
                  params: Optional[RigidParams] = None, locked: Optional[np.ndarray] = None
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels corrected against the take's rigid pairs (see the module text), in
    ``params.passes`` passes (each sees the pairs and sure partners the last mended).

    positions float [T, P, 3] (NaN absent), labels int [T, P] (-1 null or absent),
    ``locked`` bool [T, P]: samples never changed (user fixes). Returns new labels
    int32 [T, P], a bool [T, P] of the samples whose label changed, and the cost
    (m) of each sample a pass matched (NaN elsewhere).
    """
    params = params or RigidParams()
    params.check()
    pos = np.asarray(positions, np.float32)
    lab = np.asarray(labels).astype(np.int32, copy=True)
    T, P = lab.shape
    vis = np.isfinite(pos).all(2)
    lab[~vis] = -1
    locked = np.zeros((T, P), bool) if locked is None else np.asarray(locked, bool) & vis
    new, cost = lab, np.full((T, P), np.nan, np.float32)
    for _ in range(params.passes):
        got, c = _one_pass(pos, new, int(n_labels), params, vis, locked)
        if np.array_equal(got, new):
            break
        cost = np.where(got != new, c, cost)
        new = got
    return new, new != lab, np.where(new != lab, cost, np.nan).astype(np.float32)


def _one_pass(pos, lab, N, params, vis, locked):
    """One pass of the check: (labels, cost of the samples it matched). The pairs and which
    labels are rare are the take's; the rest is each frame's own, so halves of the take are
    mended side by side (PASS_THREADS; the same labels as in one piece)."""
    T, P = lab.shape
    X = label_positions(pos, lab, N)
    a, b, d, spread = rigid_pairs(X, params)
    if len(a) == 0:
        return lab, np.full((T, P), np.nan, np.float32)
    table = _partner_table(a, b, d, spread, N)
    held = held_share(lab, N)
    rare = (held > 0) & (held < RARE_SHARE)
    half = max(1, -(-T // PASS_THREADS) if T >= 2 * _MIN_SPLIT else T)
    spans = [(s, min(T, s + half)) for s in range(0, T, half)]
    def mend(span):
        s, e = span
        return _mend_frames(*(v[s:e] for v in (pos, lab, X, vis, locked)), (a, b, d), table, rare, params)
    done = map_threads(mend, spans, PASS_THREADS)
    return np.concatenate([n for n, _ in done]), np.concatenate([c for _, c in done])


def _mend_frames(pos, lab, X, vis, locked, pairs, table, rare, params):
    """Steps 2 and 3 of the check on a span of frames (the take's pairs ``pairs`` (a, b,
    distance), their partner ``table`` and ``rare`` labels): (labels, cost of the samples
    it matched)."""
    T, P = lab.shape
    N = X.shape[1]
    a, b, d = pairs
    idx, pid, dist = table
    cost_out = np.full((T, P), np.nan, np.float32)
    miss = _partner_miss(X, a, b, d, pid, params.min_partners)
    t_l, p_l = np.nonzero(lab >= 0)
    l_l = lab[t_l, p_l]
    # NaN miss: too few partners, kept
    bad = ((miss[t_l, l_l] > params.release) | rare[l_l]) & ~locked[t_l, p_l]
    # Released samples: their labels and points are open again, the rest is sure.
    sure = X.copy()
    sure[t_l[bad], l_l[bad]] = np.nan
    label_open = ~np.isfinite(sure[..., 0])  # [T, N]: missing or released
    point_open = vis & ~locked & (lab < 0)
    point_open[t_l[bad], p_l[bad]] = True
    cand_t, cand_p, cand_l, cand_c = [], [], [], []
    usable = ((~np.isnan(dist)).sum(1) >= params.min_partners) & ~rare  # labels with enough trusted partners
    for s in range(0, T, _CHUNK):
        e = min(T, s + _CHUNK)
        tt, pp, col = open_pairs(point_open, label_open & usable, s, e)
        if len(tt) == 0:
            continue
        ref = sure[tt[:, None], idx[col]]
        # Too few sure partners (the release took most of a group): measure against
        # the current labels instead, leaving out the point's own old label.
        few = (np.isfinite(ref[..., 0]) & ~np.isnan(dist[col])).sum(1) < params.min_partners
        if few.any():
            alt = X[tt[few][:, None], idx[col[few]]]
            alt[idx[col[few]] == lab[tt[few], pp[few]][:, None]] = np.nan
            ref[few] = alt
        c = _median_miss(pos[tt, pp], ref, dist[col], params.min_partners)
        # a rare label's point has no pairs of its own to prefer: any fit a kept sample
        # would pass (``release``) is better evidence
        held_rare = rare[np.maximum(lab[tt, pp], 0)] & (lab[tt, pp] >= 0)
        ok = c < np.where(held_rare, params.release, params.accept)
        cand_t.append(tt[ok]); cand_p.append(pp[ok]); cand_l.append(col[ok].astype(np.int32)); cand_c.append(c[ok])
    new = lab.copy()
    new[t_l[bad], p_l[bad]] = -1
    if cand_t:
        ct, cp, cl, cc = (np.concatenate(v) for v in (cand_t, cand_p, cand_l, cand_c))
        won = match_open(ct, cp, cl, cc, P, N)
        new[ct[won], cp[won]] = cl[won]
        cost_out[ct[won], cp[won]] = cc[won]
    tr, pr, lr = t_l[bad], p_l[bad], l_l[bad]  # the released samples and their old labels
    # A point only just off its label (MARGINAL) that took another one while its own went
    # to nobody replaced two network labels by one geometric guess: undone. (CMU 85_02's
    # take-off: the right wrist marker 1.1 cm off its partners, the left one 1.3 cm, and the
    # left one fitting the right wrist's partners within 4 mm by chance.)
    taken = taken_labels(new, T, N)
    steal = (new[tr, pr] >= 0) & (new[tr, pr] != lr) & ~taken[tr, lr] & (miss[tr, lr] < MARGINAL * params.release) \
        & ~rare[lr]
    new[tr[steal], pr[steal]] = lr[steal]
    cost_out[tr[steal], pr[steal]] = np.nan
    # A released sample nothing better claimed keeps its label where that is still free.
    back = new[tr, pr] < 0
    tb, pb_, lb = tr[back], pr[back], lr[back]
    free = ~taken_labels(new, T, N)[tb, lb]
    new[tb[free], pb_[free]] = lb[free]
    return new, cost_out
