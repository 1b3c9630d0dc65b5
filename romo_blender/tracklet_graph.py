"""Tracklet graph: candidate edges between points of nearby frames, and the
greedy K-partite clustering that links them into tracklets (RoMo, "Tracklet
Generation and Labeling").

Nodes are the visible samples of a take, flattened in (frame, slot) order.
An edge joins two nodes of different frames with weight

    w = w_pos + lambda_fet * w_fet,  w_pos = |p_i - p_j|,  w_fet = 1 - cos(f_i, f_j)

and is dropped when w_pos > th_pos or w_fet > th_fet.

The greedy takes edges lightest first and accepts one when the merged cluster
still holds at most one node per frame. With edges between adjacent frames
every cluster is a run of consecutive frames, so that check reduces to "the
earlier node has no successor yet and the later node no predecessor": greedy
clustering is exactly greedy matching of each frame to the next. Bridging a
short occlusion then links the tails of those chains to heads up to ``window``
frames later, again by greedy matching; links only go forward in time, so the
result is always a set of time-ordered chains, i.e. valid K-partite clusters.
Greedy matching itself is vectorised as rounds of locally dominant edges, which
give the same result as the sequential lowest-weight-first loop.

Distances are in metres. Thresholds are specified per frame step of a 120 Hz
capture and scale with elapsed time (see ``pos_radius``).
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

REFERENCE_RATE = 120.0  # Hz at which th_pos and window are specified

# The 27 cells around (and including) a cell: with cells as wide as the search
# radius, every point within the radius lies in one of them.
_OFFSETS = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)],
                    dtype=np.int64)
_HASH = np.array([73856093, 19349663, 83492791], dtype=np.int64)
_KEY_MAX = np.iinfo(np.int64).max


@dataclass
class Nodes:
    """The visible samples of a take, in (frame, slot) order."""

    frame: np.ndarray  # int32 [n]
    slot: np.ndarray  # int32 [n]
    flat: np.ndarray  # int64 [n], frame * points + slot: row in the [T*P, ...] views
    pos: np.ndarray  # float32 [n, 3] metres
    n_frames: int
    n_points: int

    def __len__(self):
        return len(self.frame)


def flatten_nodes(positions: np.ndarray) -> Nodes:
    """Nodes of a padded take; a sample with any non-finite coordinate is absent."""
    positions = np.asarray(positions, dtype=np.float32)
    T, P = positions.shape[:2]
    flat = np.flatnonzero(np.isfinite(positions).all(axis=2).ravel())
    frame, slot = np.divmod(flat, P)
    return Nodes(frame.astype(np.int32), slot.astype(np.int32), flat,
                 positions.reshape(T * P, 3)[flat], T, P)


def pos_radius(th_pos: float, frame_rate: float, gap: int) -> float:
    """Largest distance a point may move over ``gap`` frames at ``frame_rate``.

    ``th_pos`` is the displacement allowed per frame step at 120 Hz, i.e. a
    speed limit of th_pos * 120 m/s; the radius is that speed times the elapsed
    time gap / frame_rate. A 60 Hz capture thus allows 2 * th_pos per frame,
    a 240 Hz capture th_pos / 2.
    """
    return float(th_pos) * (REFERENCE_RATE / float(frame_rate)) * int(gap)


def pairs_within(src_frame, src_pos, dst_frame, dst_pos, gap: int, radius: float,
                 chunk_frames: int = 1024) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (i, j) with dst_frame[j] == src_frame[i] + gap and |src_pos[i] - dst_pos[j]| <= radius.

    Both inputs must be sorted by frame. A uniform grid of cells ``radius`` wide
    is hashed per frame into a dense bucket table for a chunk of frames, so a
    query is 27 table look-ups rather than a scan of the frame. Returns
    (i int64, j int64, distance float32).
    """
    out_i, out_j, out_d = [], [], []
    if len(src_frame) == 0 or len(dst_frame) == 0 or radius <= 0:
        e = np.zeros(0, np.int64)
        return e, e.copy(), np.zeros(0, np.float32)
    inv = 1.0 / radius
    src_cell = np.floor(src_pos * inv).astype(np.int64)
    dst_cell = np.floor(dst_pos * inv).astype(np.int64)
    per_frame = np.bincount(dst_frame).max()
    # Buckets per frame: a power of two well above the points per frame keeps
    # hash collisions (filtered out below) rare.
    n_buckets = 1 << int(np.ceil(np.log2(max(16, 8 * per_frame))))
    mask = n_buckets - 1
    f_first = int(min(src_frame[0], dst_frame[0] - gap))
    f_last = int(max(src_frame[-1], dst_frame[-1] - gap))
    for f0 in range(f_first, f_last + 1, chunk_frames):
        f1 = f0 + chunk_frames
        s0, s1 = np.searchsorted(src_frame, [f0, f1])
        d0, d1 = np.searchsorted(dst_frame, [f0 + gap, f1 + gap])
        if s0 == s1 or d0 == d1:
            continue
        # Bucket table of the destination nodes, indexed by source-frame - f0.
        dkey = (dst_frame[d0:d1].astype(np.int64) - gap - f0) * n_buckets \
            + ((dst_cell[d0:d1] * _HASH).sum(axis=1) & mask)  # sum of products: cheap mixing
        order = np.argsort(dkey, kind="stable")
        counts = np.bincount(dkey, minlength=chunk_frames * n_buckets)
        starts = np.cumsum(counts) - counts
        sbase = (src_frame[s0:s1].astype(np.int64) - f0) * n_buckets
        shash = (src_cell[s0:s1] * _HASH).sum(axis=1)
        q_list, o_list, st_list, n_list = [], [], [], []
        for k, off in enumerate(_OFFSETS):
            key = sbase + ((shash + int(off @ _HASH)) & mask)
            cnt = counts[key]
            hit = np.flatnonzero(cnt)
            if hit.size:
                q_list.append(hit)
                o_list.append(np.full(hit.size, k, np.int8))
                st_list.append(starts[key[hit]])
                n_list.append(cnt[hit])
        if not q_list:
            continue
        q = np.concatenate(q_list)
        o = np.concatenate(o_list)
        st = np.concatenate(st_list)
        n = np.concatenate(n_list)
        total = int(n.sum())
        rep = np.repeat(np.arange(q.size), n)
        within = np.arange(total) - np.repeat(np.cumsum(n) - n, n)
        j = order[st[rep] + within] + d0
        i = q[rep] + s0
        # Drop bucket collisions (other cells hashed alike) so no pair repeats.
        same = (dst_cell[j] - src_cell[i] == _OFFSETS[o[rep]]).all(axis=1)
        i, j = i[same], j[same]
        d = np.sqrt(((src_pos[i] - dst_pos[j]) ** 2).sum(axis=1))
        near = d <= radius
        out_i.append(i[near])
        out_j.append(j[near])
        out_d.append(d[near].astype(np.float32))
    if not out_i:
        e = np.zeros(0, np.int64)
        return e, e.copy(), np.zeros(0, np.float32)
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_d)


class FeatureCosine:
    """Cosine distance between per-sample features, gathered lazily per edge.

    Keeps only the inverse norms (one float per sample) besides the caller's
    [T, P, F] array, so a long take's features are never copied.
    """

    def __init__(self, features: np.ndarray):
        T, P, F = features.shape
        self.rows = features.reshape(T * P, F)
        norm = np.sqrt(np.einsum("ij,ij->i", self.rows, self.rows, dtype=np.float32))
        with np.errstate(divide="ignore"):
            self.inv = np.where(norm > 0, 1.0 / norm, 0.0).astype(np.float32)

    def distance(self, flat_a: np.ndarray, flat_b: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
        out = np.empty(len(flat_a), np.float32)
        for s in range(0, len(flat_a), chunk):
            a, b = flat_a[s:s + chunk], flat_b[s:s + chunk]
            cos = np.einsum("ij,ij->i", self.rows[a], self.rows[b], dtype=np.float32)
            out[s:s + chunk] = 1.0 - cos * self.inv[a] * self.inv[b]
        return np.clip(out, 0.0, 2.0, out=out)


def sortable_key(weight: np.ndarray) -> np.ndarray:
    """int64 keys that order like (float32 weight, edge index): unique, for greedy ties."""
    bits = np.asarray(weight, dtype=np.float32).view(np.int32).astype(np.int64)
    # Negative floats order backwards in their bit pattern.
    bits = np.where(bits < 0, -(bits & 0x7FFFFFFF), bits)
    return (bits << 32) + np.arange(len(bits), dtype=np.int64)


def greedy_matching(left: np.ndarray, right: np.ndarray, key: np.ndarray,
                    n_left: int, n_right: int) -> np.ndarray:
    """Greedy matching, smallest key first: bool mask of the accepted edges.

    Same result as sorting the edges and accepting each whose two ends are
    still free, computed in rounds: an edge with the smallest live key at both
    of its ends is certainly accepted by that loop, so all such edges are taken
    at once and the edges touching their ends removed. Keys must be unique.
    """
    accepted = np.zeros(len(key), bool)
    used_l = np.zeros(n_left, bool)
    used_r = np.zeros(n_right, bool)
    live = np.arange(len(key))
    best_l = np.empty(n_left, np.int64)
    best_r = np.empty(n_right, np.int64)
    while live.size:
        k, l, r = key[live], left[live], right[live]
        best_l[l] = _KEY_MAX
        best_r[r] = _KEY_MAX
        np.minimum.at(best_l, l, k)
        np.minimum.at(best_r, r, k)
        win = (best_l[l] == k) & (best_r[r] == k)
        accepted[live[win]] = True
        used_l[l[win]] = True
        used_r[r[win]] = True
        keep = ~(used_l[l] | used_r[r])
        live = live[keep]
    return accepted


def _edge_weights(nodes: Nodes, i, j, dist, gap_scale, cosine: Optional[FeatureCosine],
                  lambda_fet: float, th_fet: float):
    """Weights of candidate edges (metres at 120 Hz) and the mask of those kept."""
    w = dist * np.float32(gap_scale)
    if cosine is None:
        return w, np.ones(len(w), bool)
    fd = cosine.distance(nodes.flat[i], nodes.flat[j])
    keep = fd <= th_fet
    w += np.float32(lambda_fet) * fd
    return w, keep


def link_chains(nodes: Nodes, frame_rate: float, th_pos: float, lambda_fet: float,
                th_fet: float, max_gap: int, cosine: Optional[FeatureCosine] = None):
    """Successor / predecessor of each node (-1 none) after greedy clustering.

    Stage one matches every frame to the next; stage two bridges occlusions by
    matching chain tails to chain heads 2..max_gap frames later, comparing the
    head with the tail's constant-velocity prediction.
    """
    n = len(nodes)
    succ = np.full(n, -1, np.int64)
    pred = np.full(n, -1, np.int64)
    scale = frame_rate / REFERENCE_RATE  # distances -> metres per 120 Hz step
    i, j, d = pairs_within(nodes.frame, nodes.pos, nodes.frame, nodes.pos, 1,
                           pos_radius(th_pos, frame_rate, 1))
    w, keep = _edge_weights(nodes, i, j, d, scale, cosine, lambda_fet, th_fet)
    i, j, w = i[keep], j[keep], w[keep]
    won = greedy_matching(i, j, sortable_key(w), n, n)
    succ[i[won]] = j[won]
    pred[j[won]] = i[won]
    del i, j, d, w, keep, won
    if max_gap < 2:
        return succ, pred

    tails = np.flatnonzero(succ < 0)
    heads = np.flatnonzero(pred < 0)
    # Per-frame velocity of each tail from its predecessor; zero for singletons.
    tp = pred[tails]
    has = tp >= 0
    vel = np.zeros((len(tails), 3), np.float32)
    vel[has] = (nodes.pos[tails[has]] - nodes.pos[tp[has]]) / \
        (nodes.frame[tails[has]] - nodes.frame[tp[has]])[:, None].astype(np.float32)
    bi, bj, bw = [], [], []
    for gap in range(2, max_gap + 1):
        predicted = nodes.pos[tails] + vel * np.float32(gap)
        i, j, d = pairs_within(nodes.frame[tails], predicted, nodes.frame[heads],
                               nodes.pos[heads], gap, pos_radius(th_pos, frame_rate, gap))
        i, j = tails[i], heads[j]
        w, keep = _edge_weights(nodes, i, j, d, scale, cosine, lambda_fet, th_fet)
        bi.append(i[keep])
        bj.append(j[keep])
        bw.append(w[keep])
    i, j, w = np.concatenate(bi), np.concatenate(bj), np.concatenate(bw)
    won = greedy_matching(i, j, sortable_key(w), n, n)
    succ[i[won]] = j[won]
    pred[j[won]] = i[won]
    return succ, pred


def chain_ids(pred: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tracklet id and rank within it for each node, by pointer jumping on ``pred``.

    Returns (tid int32 [n], order int64 [n], starts int64 [K+1]): ``order``
    lists the nodes tracklet by tracklet in time order, tracklet k occupying
    order[starts[k]:starts[k+1]]. Ids follow the order of the first nodes.
    """
    n = len(pred)
    is_head = pred < 0
    ptr = np.where(is_head, np.arange(n), pred)
    depth = (~is_head).astype(np.int64)
    # List ranking: after round r each node points 2^r steps up its chain.
    while True:
        up = ptr[ptr]
        if np.array_equal(up, ptr):
            break
        depth += depth[ptr]
        ptr = up
    head_id = np.cumsum(is_head) - 1
    tid = head_id[ptr].astype(np.int32)
    sizes = np.bincount(tid, minlength=int(is_head.sum()))
    starts = np.zeros(len(sizes) + 1, np.int64)
    np.cumsum(sizes, out=starts[1:])
    order = np.empty(n, np.int64)
    order[starts[tid] + depth] = np.arange(n)
    return tid, order, starts
