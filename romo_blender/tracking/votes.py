"""Tracklet labelling: L-q tracklet scores, splitting at persistent label
changes and at conflicting user fixes, and per-frame conflict resolution.

Works on tracklets given as (order, starts) from ``tracklet_graph.chain_ids``:
tracklet k is the nodes order[starts[k]:starts[k+1]] in time order. Label
index N (the last confidence column) is null; outputs use -1 for null.
"""

import numpy as np

from ..parallel import map_threads
from .graph import greedy_matching

FIX_NONE = -2  # "no fix" in a fix array; -1 fixes a sample to null

_ROWS = 1 << 13  # confidence rows read at a time: cache-sized blocks
ARGMAX_THREADS = 2  # node_argmax's blocks side by side: a 10-minute take's 1.2 GB read in half the time


def _row_blocks(conf_rows: np.ndarray, flat: np.ndarray):
    """(start, float32 rows) blocks of confidence rows for nodes in frame
    order, which read the [T*P, N+1] array (float16 allowed, or anything whose ``take``
    gives such rows: labelling.top_scores.TopScores) nearly sequentially."""
    for s in range(0, len(flat), _ROWS):
        yield s, conf_rows.take(flat[s:s + _ROWS], axis=0).astype(np.float32, copy=False)


def probabilities(scores, t, p, column) -> np.ndarray:
    """float32 scores[t, p, column] of a dense [T, P, N+1] array, or of anything that looks
    its probabilities up with ``at(t, p, column)`` (labelling.top_scores.TopScores)."""
    if hasattr(scores, "at"):
        return scores.at(t, p, column)
    return np.asarray(scores[t, p, column], np.float32)


def node_argmax(conf_rows: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Per-frame label (argmax of the confidences, N = null) of each node. float16 rows
    without a sign bit set (confidences are >= 0) order as their bit patterns do, so their
    argmax is taken on those as int16 (2.6x faster than converting them), the same index."""
    out = np.empty(len(flat), np.int32)
    if conf_rows.dtype != np.float16:
        for s, rows in _row_blocks(conf_rows, flat):
            out[s:s + len(rows)] = rows.argmax(axis=1)
        return out

    def block(s):
        bits = np.take(conf_rows, flat[s:s + _ROWS], axis=0).view(np.int16)
        negative = (bits < 0).any()  # -0.0 or below: the float order differs from the bits'
        out[s:s + len(bits)] = (bits.view(np.float16).astype(np.float32) if negative else bits).argmax(axis=1)

    map_threads(block, range(0, len(flat), _ROWS), ARGMAX_THREADS)  # gathers and argmax release the GIL
    return out


def _cut_between(seq: np.ndarray, a: int, b: int, la: int, lb: int) -> int:
    """Cut position in (a, b] that best agrees with la before it and lb from it on."""
    mid = seq[a + 1:b]
    if mid.size == 0:
        return b
    # score(c) = #la in seq[a+1:c] + #lb in seq[c:b], for c = a+1 .. b
    got_a = np.concatenate([[0], np.cumsum(mid == la)])
    got_b = np.concatenate([np.cumsum((mid == lb)[::-1])[::-1], [0]])
    return a + 1 + int(np.argmax(got_a + got_b))


def _merge_runs(trk, lab, ps, pe):
    """Join consecutive runs of one tracklet that carry the same label."""
    if len(ps) == 0:
        return trk, lab, ps, pe
    dup = np.zeros(len(ps), bool)
    dup[1:] = (trk[1:] == trk[:-1]) & (lab[1:] == lab[:-1])
    first = np.flatnonzero(~dup)
    last = np.append(first[1:], len(ps)) - 1
    return trk[first], lab[first], ps[first], pe[last]


def split_cuts(seq: np.ndarray, starts: np.ndarray, min_run: int, null: int) -> np.ndarray:
    """Positions (in tracklet order) where a tracklet's labels change for good.

    A run of at least ``min_run`` equal per-frame labels is persistent; shorter
    runs are noise. A persistent run between two runs of one other label
    (A W A) is a burst of network error, not a swap, and is dropped, as are
    null runs (the network losing confidence, e.g. near occlusions). Where one
    tracklet then changes from one label to another, it is cut where the
    per-frame labels agree best with the two sides. Returns sorted int64
    positions: a new tracklet begins there.
    """
    n = len(seq)
    if n == 0 or min_run < 1:
        return np.zeros(0, np.int64)
    new_trk = np.zeros(n, bool)
    new_trk[starts[:-1][starts[:-1] < n]] = True
    brk = new_trk.copy()
    brk[1:] |= seq[1:] != seq[:-1]
    run_start = np.flatnonzero(brk)
    run_end = np.append(run_start[1:], n)  # exclusive
    keep = ((run_end - run_start) >= min_run) & (seq[run_start] != null)
    ps, pe = run_start[keep], run_end[keep]
    trk = (np.cumsum(new_trk) - 1)[ps]
    lab = seq[ps]
    trk, lab, ps, pe = _merge_runs(trk, lab, ps, pe)
    while len(ps) >= 3:
        inner = np.zeros(len(ps), bool)
        inner[1:-1] = (trk[:-2] == trk[2:]) & (trk[1:-1] == trk[:-2]) & (lab[:-2] == lab[2:])
        if not inner.any():
            break
        trk, lab, ps, pe = _merge_runs(trk[~inner], lab[~inner], ps[~inner], pe[~inner])
    cand = np.flatnonzero(trk[1:] == trk[:-1])  # consecutive runs differ in label after merging
    cuts = [_cut_between(seq, int(pe[c]) - 1, int(ps[c + 1]), int(lab[c]), int(lab[c + 1]))
            for c in cand]
    return np.asarray(cuts, np.int64)


def fix_cuts(fixed_seq: np.ndarray, seq: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Cut positions between consecutive fixed samples of a tracklet with different fixes."""
    pos = np.flatnonzero(fixed_seq != FIX_NONE)
    if pos.size < 2:
        return np.zeros(0, np.int64)
    trk = np.searchsorted(starts, pos, side="right") - 1
    lab = fixed_seq[pos]
    cand = np.flatnonzero((trk[1:] == trk[:-1]) & (lab[1:] != lab[:-1]))
    return np.asarray([_cut_between(seq, int(pos[c]), int(pos[c + 1]), int(lab[c]), int(lab[c + 1]))
                       for c in cand], np.int64)


def apply_cuts(starts: np.ndarray, cuts: np.ndarray) -> np.ndarray:
    """Tracklet starts with the cut positions added as new tracklets."""
    if cuts.size == 0:
        return starts
    return np.union1d(starts, cuts).astype(np.int64)


def tracklet_scores(conf_rows: np.ndarray, flat: np.ndarray, node_trk: np.ndarray,
                    node_label: np.ndarray, n_tracklets: int, q: float) -> np.ndarray:
    """L-q norm of each tracklet's confidences per label, float64 [K, N+1].

    Nodes in frame order: ``flat`` their confidence rows, ``node_trk`` their
    tracklet, ``node_label`` their per-frame argmax. q > 0: (sum_i c_i^q)^(1/q),
    q = 1 the sum. q = 0 is voting: the count of samples whose per-frame argmax
    is the label, plus half the mean confidence to break ties between counts.
    """
    K, L = n_tracklets, conf_rows.shape[1]
    power = 1.0 if q == 0 else float(q)
    sums = np.zeros((K, L), np.float64)
    for s, rows in _row_blocks(conf_rows, flat):
        if power != 1.0:
            rows = np.power(np.abs(rows), power)
        # Group the block's rows by tracklet and add each group's sum.
        trk = node_trk[s:s + len(rows)]
        o = np.argsort(trk, kind="stable")
        ts = np.take(trk, o)
        first = np.flatnonzero(np.r_[True, ts[1:] != ts[:-1]])
        sums[np.take(ts, first)] += np.add.reduceat(np.take(rows, o, axis=0), first, axis=0)
    length = np.bincount(node_trk, minlength=K).astype(np.float64)
    if q == 0:
        votes = np.bincount(node_trk.astype(np.int64) * L + node_label, minlength=K * L)
        return votes.reshape(K, L) + 0.5 * sums / np.maximum(length, 1.0)[:, None]
    return sums if power == 1.0 else sums ** (1.0 / power)


def normalised_scores(scores: np.ndarray, starts: np.ndarray, q: float) -> np.ndarray:
    """Scores as a per-sample confidence in [0, 1]: the vote share for q = 0, the power mean otherwise."""
    length = np.maximum(np.diff(starts), 1).astype(np.float64)[:, None]
    if q == 0:
        return np.floor(scores) / length
    return scores / length ** (1.0 / q)


def resolve_conflicts(frame: np.ndarray, trk: np.ndarray, scores: np.ndarray,
                      forced: np.ndarray, fixed: np.ndarray, n_frames: int,
                      candidates: int = 4) -> np.ndarray:
    """Label of each node (N = null) so that each non-null label is used once per frame.

    Nodes in time order of their tracklets' samples; ``trk`` their tracklet,
    ``forced`` [K] a tracklet's fixed label (FIX_NONE if none), ``fixed`` [n]
    a node's own fix. Each node first takes its tracklet's best label; in
    frames where a label is then taken twice, the nodes there are matched to
    labels greedily by priority (own fix, then tracklet fix, then tracklet
    score), each node choosing among its tracklet's ``candidates`` best labels
    that beat null, null otherwise.
    """
    K, L = scores.shape
    null = L - 1
    best = scores.argmax(axis=1)
    best = np.where(forced != FIX_NONE, np.where(forced < 0, null, forced), best)
    label = best[trk]
    own = fixed != FIX_NONE
    label[own] = np.where(fixed[own] < 0, null, fixed[own])
    real = label != null
    key = frame[real].astype(np.int64) * null + label[real]
    clash = np.bincount(key, minlength=n_frames * null) > 1
    if not clash.any():
        return label
    bad_frames = np.zeros(n_frames, bool)
    bad_frames[np.flatnonzero(clash) // null] = True
    sub = np.flatnonzero(bad_frames[frame])
    # Candidate labels per tracklet: best ones first, only those beating null.
    candidates = min(candidates, L)
    top = np.argsort(-scores, axis=1, kind="stable")[:, :candidates]
    top_s = np.take_along_axis(scores, top, axis=1)
    ok = (top != null) & (top_s > scores[:, null:null + 1])
    st = trk[sub]
    cand_node = np.repeat(sub, candidates)
    cand_lab = top[st].ravel()
    cand_ok = ok[st].ravel()
    pri = top_s[st].ravel()
    tier = np.zeros(len(cand_node), np.int64)
    # Forced tracklets offer only their fixed label, ahead of every score.
    f = forced[trk[cand_node]]
    is_f = f != FIX_NONE
    cand_lab = np.where(is_f, f, cand_lab)
    cand_ok = np.where(is_f, (f >= 0) & (np.arange(len(cand_node)) % candidates == 0), cand_ok)
    tier[is_f] = 1
    fx = fixed[cand_node]
    is_x = fx != FIX_NONE
    cand_lab = np.where(is_x, fx, cand_lab)
    cand_ok = np.where(is_x, (fx >= 0) & (np.arange(len(cand_node)) % candidates == 0), cand_ok)
    tier[is_x] = 2
    cand_node, cand_lab, pri, tier = cand_node[cand_ok], cand_lab[cand_ok], pri[cand_ok], tier[cand_ok]
    # Rank: higher tier, then higher score, first; index breaks ties.
    rank = np.empty(len(pri), np.int64)
    rank[np.lexsort((-pri, -tier))] = np.arange(len(pri))
    slot_key = frame[cand_node].astype(np.int64) * null + cand_lab
    uniq, right = np.unique(slot_key, return_inverse=True)
    won = greedy_matching(cand_node, right, rank, len(frame), len(uniq))
    label[sub] = null
    label[cand_node[won]] = cand_lab[won]
    return label
