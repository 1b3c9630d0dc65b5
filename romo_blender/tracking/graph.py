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
clustering is exactly greedy matching of each frame to the next. A second
greedy matching then links chain tails to chain heads 1..``window`` frames
later against the tail's constant-velocity prediction (short occlusions, and
fast points that outran th_pos); links only go forward in time, so the result
is always a set of time-ordered chains, i.e. valid K-partite clusters. This
two-stage order (adjacent frames first) is where it departs from one global
lowest-weight-first pass over all gaps.
Greedy matching itself is vectorised as rounds of locally dominant edges, which
give the same result as the sequential lowest-weight-first loop.

Distances are in metres. Thresholds are specified per frame step of a 120 Hz
capture and scale with elapsed time (see ``pos_radius``).
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..constants import REFERENCE_RATE
from ..parallel import map_threads

# Threads for edge building. 1: on this 2-core machine a second thread made
# the 10-minute take 35% slower under load (cache and memory bandwidth shared).
THREADS = 1
# Adjacent-frame matching (``_match_adjacent``): chunks of 512 frames of 90 points, large
# enough that numpy's calls, not Python, hold the time, so two threads run side by side
# (1.9x on 2 cores); each chunk's edges are dropped once it is matched.
ADJACENT_THREADS = 2
ADJACENT_TABLE = 1 << 19
_VELOCITY_SPAN = 1 << 16  # nodes per span of label_velocities
_FEATURE_BATCH = 1 << 13  # edges per feature-distance batch
# Largest change of a point's per-frame step (m per 120 Hz frame, i.e. acceleration * dt^2)
# for its label-derived velocity to be trusted: 2 cm is 290 m/s^2, beyond a hand's in a flip.
MAX_STEP_CHANGE = 0.02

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


def _bucket_count(points_per_frame: int) -> int:
    """Hash buckets per frame: a power of two well above the points per frame
    (few collisions) in which the 27 neighbour offsets hash apart.

    The hash is linear, so the 27 neighbours of any cell land in distinct
    buckets exactly when the offsets do; then no pair is found twice, and a
    colliding far cell only adds candidates that the distance test removes.
    """
    m = 1 << int(np.ceil(np.log2(max(64, 8 * points_per_frame))))
    while len(np.unique((_OFFSETS @ _HASH) & (m - 1))) < len(_OFFSETS):
        m *= 2
    return m


def _cell_hash(pos: np.ndarray, inv: np.float32, mask: int) -> np.ndarray:
    """Bucket of each point's grid cell: a linear hash mod mask + 1, in int32
    (wrapping int32 products keep the arithmetic mod 2^32, hence mod mask + 1)."""
    h = np.zeros(len(pos), np.int32)
    for k in range(3):
        h += np.floor(pos[:, k] * inv).astype(np.int32) * np.int32(_HASH[k])
    return h & np.int32(mask)


def pairs_within(src_frame, src_pos, dst_frame, dst_pos, gap: int, radius: float,
                 table_size: int = 1 << 13) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (i, j) with dst_frame[j] == src_frame[i] + gap and |src_pos[i] - dst_pos[j]| <= radius,
    as (i int32, j int32, distance float32); see ``FrameGrid``."""
    grid = FrameGrid(src_frame, src_pos, dst_frame, dst_pos, gap, radius, table_size)
    parts = [p for p in map(grid.pairs, range(grid.n_chunks)) if p is not None]
    if not parts:
        e = np.zeros(0, np.int32)
        return e, e.copy(), np.zeros(0, np.float32)
    return tuple(np.concatenate(p) for p in zip(*parts))


class FrameGrid:
    """Spatial hash for finding the points of frame t + gap near points of frame t.

    Both inputs must be sorted by frame. A uniform grid of cells ``radius``
    wide is hashed per frame into a dense bucket table covering a chunk of
    frames (``table_size`` buckets), so a query is 27 table look-ups rather
    than a scan of the frame. Chunks are small (8 frames of 90 points) so
    that the feature rows their edges read stay in cache. ``pairs(c)``
    answers chunk c on its own, so chunks can run on several threads.
    """

    def __init__(self, src_frame, src_pos, dst_frame, dst_pos, gap: int, radius: float,
                 table_size: int = 1 << 13):
        self.n_chunks = 0
        if len(src_frame) == 0 or len(dst_frame) == 0 or radius <= 0:
            return
        inv = np.float32(1.0 / radius)
        self.n_buckets = _bucket_count(int(np.bincount(dst_frame).max()))
        mask = self.n_buckets - 1
        # Hashes reduced mod n_buckets up front: int32 keeps the look-ups light.
        self.src_hash = _cell_hash(src_pos, inv, mask)
        self.dst_hash = self.src_hash if dst_pos is src_pos else _cell_hash(dst_pos, inv, mask)
        self.off_hash = ((_OFFSETS @ _HASH) & mask).astype(np.int32)[None, :]
        # Coordinates as separate arrays: 1-D gathers are much faster than row gathers.
        self.src_xyz = [np.ascontiguousarray(src_pos[:, k]) for k in range(3)]
        self.dst_xyz = [np.ascontiguousarray(dst_pos[:, k]) for k in range(3)]
        self.src_frame, self.dst_frame, self.gap = src_frame, dst_frame, gap
        self.chunk_frames = max(1, table_size // self.n_buckets)
        self.r2 = np.float32(radius) ** 2
        f_first = int(min(src_frame[0], dst_frame[0] - gap))
        f_last = int(max(src_frame[-1], dst_frame[-1] - gap))
        self.chunk_f0 = np.arange(f_first, f_last + self.chunk_frames + 1, self.chunk_frames)
        self.src_at = np.searchsorted(src_frame, self.chunk_f0.astype(src_frame.dtype))
        self.dst_at = np.searchsorted(dst_frame, (self.chunk_f0 + gap).astype(dst_frame.dtype))
        self.n_chunks = len(self.chunk_f0) - 1

    def pairs(self, c: int):
        """(i int32, j int32, distance float32) of chunk c, or None if it has none."""
        f0 = int(self.chunk_f0[c])
        s0, s1 = int(self.src_at[c]), int(self.src_at[c + 1])
        d0, d1 = int(self.dst_at[c]), int(self.dst_at[c + 1])
        if s0 == s1 or d0 == d1:
            return None
        nb = self.n_buckets
        # Array methods (a.take, a.compress), not np.take or [] indexing: in
        # chunks this small the call overhead and [] indexing cost several-fold.
        # Bucket table of the destination nodes, indexed by source frame - f0.
        dkey = (self.dst_frame[d0:d1] - np.int32(self.gap + f0)) * np.int32(nb) + self.dst_hash[d0:d1]
        order = dkey.argsort(kind="stable").astype(np.int32)
        ds = dkey.take(order)
        new = np.empty(len(ds) + 1, bool)
        new[0] = new[-1] = True
        np.not_equal(ds[1:], ds[:-1], out=new[1:-1])
        bounds = new.nonzero()[0].astype(np.int32)  # run starts, then len(ds)
        first_of = bounds[:-1]
        occupied = ds.take(first_of)
        # Only occupied buckets are ever read from ``starts``.
        counts = np.zeros(self.chunk_frames * nb, np.int32)
        counts[occupied] = bounds[1:] - first_of
        starts = np.empty(self.chunk_frames * nb, np.int32)
        starts[occupied] = first_of
        sbase = (self.src_frame[s0:s1] - np.int32(f0)) * np.int32(nb)
        # Bucket keys [sources, 27]: pairs come out ordered by source, so
        # consecutive edges read nearby feature rows.
        key = (((self.src_hash[s0:s1, None] + self.off_hash) & np.int32(nb - 1)) + sbase[:, None]).ravel()
        cnt = counts.take(key)
        hit = cnt.nonzero()[0]
        if hit.size == 0:
            return None
        n = cnt.take(hit)
        st = starts.take(key.take(hit))
        first = n.cumsum() - n
        i = ((hit // len(_OFFSETS)).astype(np.int32) + np.int32(s0)).repeat(n)
        j = order.take(np.arange(first[-1] + n[-1], dtype=np.int32) + (st - first).repeat(n))
        j += np.int32(d0)
        (sx, sy, sz), (dx, dy, dz) = self.src_xyz, self.dst_xyz
        d2 = (sx.take(i) - dx.take(j)) ** 2
        d2 += (sy.take(i) - dy.take(j)) ** 2
        d2 += (sz.take(i) - dz.take(j)) ** 2
        near = d2 <= self.r2
        return i.compress(near), j.compress(near), np.sqrt(d2.compress(near))


class FeatureCosine:
    """Cosine distance between per-sample features, gathered lazily per edge.

    Keeps only the inverse norms (one float per sample) besides the caller's
    [T, P, F] array, so a long take's features are never copied; float16
    features work too (computed in float32). A row's inverse norm is computed
    when a block or an edge first reads it (NaN until then): the adjacent-frame
    matching converts every row's block once anyway.
    """

    def __init__(self, features: np.ndarray):
        T, P, F = features.shape
        self.rows = features.reshape(T * P, F)
        self.inv = np.full(T * P, np.nan, np.float32)

    @staticmethod
    def _inverse_norms(rows32: np.ndarray) -> np.ndarray:
        norm = np.sqrt(np.einsum("ij,ij->i", rows32, rows32))
        with np.errstate(divide="ignore"):
            return np.where(norm > 0, 1.0 / norm, 0.0).astype(np.float32)

    def _inverse(self, flat: np.ndarray) -> np.ndarray:
        """Inverse norms of rows ``flat``, computing the ones not read before."""
        inv = self.inv.take(flat)
        missing = np.isnan(inv)
        if missing.any():
            rows = flat.compress(missing)
            inv[missing] = self.inv[rows] = self._inverse_norms(
                self.rows.take(rows, axis=0).astype(np.float32, copy=False))
        return inv

    def block(self, lo: int, hi: int) -> np.ndarray:
        """float32 rows lo..hi-1, to read many edges' distances from (``distance(block=)``);
        their inverse norms are stored on the way (threads may overlap: same values)."""
        rows32 = self.rows[lo:hi].astype(np.float32, copy=False)
        self.inv[lo:hi] = self._inverse_norms(rows32)
        return rows32

    def distance(self, flat_a: np.ndarray, flat_b: np.ndarray, block=None, lo: int = 0) -> np.ndarray:
        """float32 cosine distances; callers pass cache-sized batches, and ``block`` (rows
        from ``lo``, see ``block``) when they have the rows converted already."""
        if len(flat_a) == 0:
            return np.zeros(0, np.float32)
        if block is None:
            lo = int(min(flat_a.min(), flat_b.min()))
            hi = int(max(flat_a.max(), flat_b.max())) + 1
            if self.rows.dtype != np.float32 and hi - lo <= 2 * (len(flat_a) + len(flat_b)):
                # float16 rows: converting the few frames' block an edge batch spans once is 3x
                # cheaper than converting each edge's two rows (every row is in ~6 edges)
                block = self.block(lo, hi)
        if block is not None:
            fa, fb = block.take(flat_a - lo, axis=0), block.take(flat_b - lo, axis=0)
        else:
            fa = self.rows.take(flat_a, axis=0).astype(np.float32, copy=False)
            fb = self.rows.take(flat_b, axis=0).astype(np.float32, copy=False)
        cos = np.einsum("ij,ij->i", fa, fb)
        if block is not None:  # its rows' inverse norms were stored with it
            inv_a, inv_b = self.inv.take(flat_a), self.inv.take(flat_b)
        else:
            inv_a, inv_b = self._inverse(flat_a), self._inverse(flat_b)
        out = 1.0 - cos * inv_a * inv_b
        return np.clip(out, 0.0, 2.0, out=out)


def sortable_key(weight: np.ndarray) -> np.ndarray:
    """int64 keys that order like (float32 weight, edge index): unique, for greedy ties."""
    key = np.asarray(weight, dtype=np.float32).view(np.int32).astype(np.int64)
    # Negative floats order backwards in their bit pattern.
    neg = key < 0
    if neg.any():
        key[neg] = -(key[neg] & 0x7FFFFFFF)
    key <<= 32
    key += np.arange(len(key), dtype=np.int64)
    return key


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
    best_l = np.empty(n_left, np.int64)
    best_r = np.empty(n_right, np.int64)
    live = None  # all edges, in the first round without copying them
    k, l, r = key, left, right
    while len(k):
        best_l[l] = _KEY_MAX
        best_r[r] = _KEY_MAX
        np.minimum.at(best_l, l, k)
        np.minimum.at(best_r, r, k)
        win = (np.take(best_l, l) == k) & (np.take(best_r, r) == k)
        accepted[win if live is None else np.compress(win, live)] = True
        used_l[np.compress(win, l)] = True
        used_r[np.compress(win, r)] = True
        keep = ~(np.take(used_l, l) | np.take(used_r, r))
        live = np.flatnonzero(keep) if live is None else np.compress(keep, live)
        k, l, r = np.compress(keep, k), np.compress(keep, l), np.compress(keep, r)
    return accepted


def _weighted_edges(nodes: Nodes, grid: FrameGrid, gap_scale, cosine: Optional[FeatureCosine],
                    lambda_fet: float, th_fet: float, src_index=None, dst_index=None):
    """Edges (i, j, w) of a grid query: weights in metres at 120 Hz, edges over
    th_fet dropped. Chunks run on THREADS threads (numpy releases the GIL);
    ``src_index`` / ``dst_index`` map subset positions back to node indices."""

    def chunk(c):
        got = grid.pairs(c)
        if got is None:
            return None
        i, j, d = got
        if src_index is not None:
            i, j = src_index.take(i), dst_index.take(j)
        w = d * np.float32(gap_scale)
        if cosine is not None:
            fd = _feature_distances(nodes, cosine, i, j)
            keep = fd <= th_fet
            w = (w + np.float32(lambda_fet) * fd).compress(keep)
            i, j = i.compress(keep), j.compress(keep)
        return i, j, w

    parts = [p for p in map_threads(chunk, range(grid.n_chunks), THREADS) if p is not None]
    if not parts:
        e = np.zeros(0, np.int32)
        return e, e.copy(), np.zeros(0, np.float32)
    return tuple(np.concatenate(p) for p in zip(*parts))


def _feature_distances(nodes: Nodes, cosine: FeatureCosine, i: np.ndarray, j: np.ndarray,
                       block=None, lo: int = 0) -> np.ndarray:
    """float32 cosine distances of edges (i, j), in batches whose feature rows fit in cache
    (edges ordered by source read nearby rows); ``block`` / ``lo`` as ``FeatureCosine.distance``."""
    if len(i) == 0:
        return np.zeros(0, np.float32)
    fa, fb = nodes.flat.take(i), nodes.flat.take(j)
    return np.concatenate([cosine.distance(fa[b:b + _FEATURE_BATCH], fb[b:b + _FEATURE_BATCH], block, lo)
                           for b in range(0, len(fa), _FEATURE_BATCH)])


def _two_smallest(key: np.ndarray, end: np.ndarray, n_ends: int):
    """Per end (0..n_ends-1): the edge with the smallest key and the edge with the next one
    (-1 none). Keys are ``sortable_key``'s: unique, the edge index in the low 32 bits."""
    low = np.int64(0xFFFFFFFF)
    best = np.full(n_ends, _KEY_MAX, np.int64)
    np.minimum.at(best, end, key)
    first = np.where(best < _KEY_MAX, best & low, -1)
    rest = key.copy()
    rest[first[first >= 0]] = _KEY_MAX
    best.fill(_KEY_MAX)
    np.minimum.at(best, end, rest)
    second = np.where(best < _KEY_MAX, best & low, -1)
    return first, second


def _match_frames(nodes: Nodes, grid: "FrameGrid", c: int, scale, cosine, lambda_fet, th_fet):
    """Accepted (i, j) of greedy matching between the frames of grid chunk c and the next ones.

    Matching frame t to t + 1 involves no other frame, so each chunk of source frames is
    matched on its own, in memory a chunk's edges need. Feature distances are read only
    where they can change the result: an edge that is the lightest (in position) at both
    ends, whose full weight is below the position weight of every other edge at those ends,
    is taken by the greedy whatever the other edges' features are (it has the smallest key
    at both ends), and the edges touching its ends are never needed. The rest (ends with a
    close rival) go through the full weights and ``greedy_matching``: the same result as
    matching all edges with their full weights.
    """
    got = grid.pairs(c)
    if got is None:
        return None
    i, j, d = got
    w_pos = d * np.float32(scale)  # a lower bound of each edge's full weight
    i0, j0 = int(i[0]), int(j.min())
    li, lj = i - np.int32(i0), j - np.int32(j0)
    nl, nr = int(li[-1]) + 1, int(lj.max()) + 1
    if cosine is None:
        won = greedy_matching(li, lj, sortable_key(w_pos), nl, nr)
        return i.compress(won), j.compress(won)
    # the chunk's feature rows, converted once (its frames and the next one's)
    lo = int(nodes.flat[i0])
    block = cosine.block(lo, int(nodes.flat[j0 + nr - 1]) + 1)
    key = sortable_key(w_pos)
    first_l, second_l = _two_smallest(key, li, nl)
    first_r, second_r = _two_smallest(key, lj, nr)
    cand = first_l[first_l >= 0]
    cand = cand[first_r.take(lj.take(cand)) == cand]  # lightest at both ends
    fd = _feature_distances(nodes, cosine, i.take(cand), j.take(cand), block, lo)
    w = w_pos.take(cand) + np.float32(lambda_fet) * fd
    inf = np.float32(np.inf)
    rival_l, rival_r = second_l.take(li.take(cand)), second_r.take(lj.take(cand))
    sure = (fd <= th_fet) \
        & (np.where(rival_l >= 0, w_pos.take(np.maximum(rival_l, 0)), inf) > w) \
        & (np.where(rival_r >= 0, w_pos.take(np.maximum(rival_r, 0)), inf) > w)
    sure = cand.compress(sure)
    used_l = np.zeros(nl, bool)
    used_r = np.zeros(nr, bool)
    used_l[li.take(sure)] = True
    used_r[lj.take(sure)] = True
    rest = np.flatnonzero(~(used_l.take(li) | used_r.take(lj)))  # in edge order: same ties
    ri, rj = i.take(rest), j.take(rest)
    fd = _feature_distances(nodes, cosine, ri, rj, block, lo)
    keep = fd <= th_fet
    w = (w_pos.take(rest) + np.float32(lambda_fet) * fd).compress(keep)
    ri, rj = ri.compress(keep), rj.compress(keep)
    won = greedy_matching(ri - np.int32(i0), rj - np.int32(j0), sortable_key(w), nl, nr)
    return (np.concatenate([i.take(sure), ri.compress(won)]),
            np.concatenate([j.take(sure), rj.compress(won)]))


def _match_adjacent(nodes: Nodes, src_pos, radius, scale, cosine, lambda_fet, th_fet):
    """(succ, pred) int32 from greedy matching of each frame to the next,
    frame t taken at ``src_pos`` (the positions, or predicted positions).
    Chunks of frames are matched on ADJACENT_THREADS threads (``_match_frames``)."""
    n = len(nodes)
    succ = np.full(n, -1, np.int32)
    pred = np.full(n, -1, np.int32)
    grid = FrameGrid(nodes.frame, src_pos, nodes.frame, nodes.pos, 1, radius, ADJACENT_TABLE)

    def chunk(c):
        return _match_frames(nodes, grid, c, scale, cosine, lambda_fet, th_fet)

    for got in map_threads(chunk, range(grid.n_chunks), ADJACENT_THREADS):
        if got is not None:
            succ[got[0]] = got[1]
            pred[got[1]] = got[0]
    return succ, pred


def label_predecessors(nodes: Nodes, labels: np.ndarray) -> np.ndarray:
    """int32 [n]: the node of the previous frame with the same per-frame label (-1 none).
    ``labels`` int [n], -1 = none; a label that two nodes of one frame hold is ignored."""
    out = np.full(len(nodes), -1, np.int32)
    ok = np.flatnonzero(labels >= 0)
    if ok.size == 0:
        return out
    n_lab = int(labels.max()) + 1
    # a dense [frames, labels] table of node indices: linear time, ~4 bytes per sample
    key = nodes.frame[ok].astype(np.int64) * n_lab + labels[ok]
    table = np.full(nodes.n_frames * n_lab, -1, np.int32)
    table[key] = ok
    table[np.bincount(key, minlength=len(table)) > 1] = -1
    has = key >= n_lab  # not in the first frame
    out[ok[has]] = table[key[has] - n_lab]
    out[ok[table[key] != ok]] = -1  # duplicated labels have no namesake either
    return out


def label_velocities(nodes: Nodes, labels: np.ndarray, frame_rate: float, back: int = 3) -> np.ndarray:
    """float32 [n, 3]: each node's step from its previous-frame namesake (per-frame
    ``labels``, see ``label_predecessors``), trusted only where the namesake's own step
    agrees with it (a wrong label in any of three frames makes a jump of a marker spacing).
    A node without a trusted step takes the nearest trusted one of its namesakes up to
    ``back`` frames before (one swapped frame leaves three untrusted): markers of a limb
    move alike, so even a swapped namesake's step is a good guess. 0 where none is found."""
    prev = label_predecessors(nodes, labels)
    limit = MAX_STEP_CHANGE * (REFERENCE_RATE / frame_rate) ** 2
    velocity = np.empty_like(nodes.pos)
    # Spans of nodes on two threads, each with the back + 2 frames before it that its
    # namesakes' steps read: arrays a cache holds, and 1-D gathers (several times
    # faster than row gathers).
    spans = range(0, len(prev), _VELOCITY_SPAN)

    def span(a):
        b = min(len(prev), a + _VELOCITY_SPAN)
        h = int(np.searchsorted(nodes.frame, (nodes.frame[a] - (back + 2)).astype(nodes.frame.dtype)))
        p = prev[h:b] - np.int32(h)
        p[p < 0] = -1  # namesakes before the halo: never read for the span's nodes
        has = p >= 0
        pp = np.where(has, p, 0)
        step = [np.where(has, c - c.take(pp), np.float32(0)) for c in nodes.pos[h:b].T]
        change = [c - c.take(pp) for c in step]
        jump = np.sqrt(change[0] * change[0] + change[1] * change[1] + change[2] * change[2])
        steady = has & (p.take(pp) >= 0) & (jump <= limit)
        # source of each node's velocity: itself where steady, else its nearest steady namesake
        src_of = np.where(steady, np.arange(b - h, dtype=np.int32), np.int32(-1))
        src = p
        for _ in range(back):
            cand = np.maximum(src, 0)
            ok = (src_of < 0) & (src >= 0) & steady.take(cand)
            src_of = np.where(ok, cand, src_of)
            src = np.where(src >= 0, p.take(cand), np.int32(-1))
        found, at = src_of[a - h:] >= 0, np.maximum(src_of[a - h:], 0)
        for k in range(3):
            velocity[a:b, k] = np.where(found, step[k].take(at), np.float32(0))

    map_threads(span, spans, ADJACENT_THREADS)
    return velocity


def link_chains(nodes: Nodes, frame_rate: float, th_pos: float, lambda_fet: float,
                th_fet: float, max_gap: int, cosine: Optional[FeatureCosine] = None,
                motion: bool = False, labels: Optional[np.ndarray] = None):
    """Successor / predecessor of each node (-1 none) after greedy clustering.

    Stage one matches every frame to the next; with ``motion`` it is run again
    with each point moved by its velocity, so position distances become
    constant-velocity residuals (fast points passing close ones). With
    ``labels`` (per-frame labels per node, -1 none) the velocities come from
    them (``label_velocities``) and the plain run is skipped; else from a
    first, plain run's links. Where a hand moves further in a frame than its
    markers are apart, that plain run links neighbours and its velocities
    carry the swap on; the labels' do not. Stage two
    matches chain tails to chain heads 1..max_gap frames later against the
    tail's constant-velocity prediction: it bridges occlusions and rejoins
    fast points whose raw step exceeded th_pos.
    """
    n = len(nodes)
    scale = frame_rate / REFERENCE_RATE  # distances -> metres per 120 Hz step
    radius = pos_radius(th_pos, frame_rate, 1)
    velocity = None
    if motion and labels is not None:  # one pass: velocities from the labels
        velocity = label_velocities(nodes, labels, frame_rate)
    else:
        succ, pred = _match_adjacent(nodes, nodes.pos, radius, scale, cosine, lambda_fet, th_fet)
        if motion:
            has = pred >= 0
            velocity = np.zeros_like(nodes.pos)
            velocity[has] = nodes.pos[has] - np.take(nodes.pos, pred[has], axis=0)
    if velocity is not None:
        succ, pred = _match_adjacent(nodes, nodes.pos + velocity, radius, scale, cosine, lambda_fet, th_fet)
    # Bridging starts at gap 1: a chain broken because a fast point moved
    # further than th_pos in one frame is rejoined when the step is close to
    # its predicted one (residual within th_pos).
    tails = np.flatnonzero(succ < 0).astype(np.int32)
    heads = np.flatnonzero(pred < 0).astype(np.int32)
    # Per-frame velocity of each tail from its predecessor; zero for singletons.
    tp = pred[tails]
    has = tp >= 0
    vel = np.zeros((len(tails), 3), np.float32)
    vel[has] = (nodes.pos[tails[has]] - nodes.pos[tp[has]]) / \
        (nodes.frame[tails[has]] - nodes.frame[tp[has]])[:, None].astype(np.float32)
    bi, bj, bw = [], [], []
    for gap in range(1, max(1, max_gap) + 1):
        predicted = nodes.pos[tails] + vel * np.float32(gap)
        grid = FrameGrid(nodes.frame[tails], predicted, nodes.frame[heads], nodes.pos[heads], gap,
                         pos_radius(th_pos, frame_rate, gap))
        i, j, w = _weighted_edges(nodes, grid, scale, cosine, lambda_fet, th_fet, tails, heads)
        bi.append(i)
        bj.append(j)
        bw.append(w)
    i, j, w = np.concatenate(bi), np.concatenate(bj), np.concatenate(bw)
    won = greedy_matching(i, j, sortable_key(w), n, n)
    succ[i[won]] = j[won]
    pred[j[won]] = i[won]
    return succ, pred


def chain_ids(pred: np.ndarray, block: int = 1 << 13) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tracklet id and rank within it for each node, from ``pred``.

    ``pred`` must point to earlier nodes (links go forward in time and nodes
    are in frame order). Blocks of nodes are resolved in turn: inside a block,
    pointer jumping finds each node's first ancestor in the block, whose root
    and depth are known from its earlier-block predecessor (or it is a head).

    Returns (tid int32 [n], order int64 [n], starts int64 [K+1]): ``order``
    lists the nodes tracklet by tracklet in time order, tracklet k occupying
    order[starts[k]:starts[k+1]]. Ids follow the order of the first nodes.
    """
    n = len(pred)
    is_head = pred < 0
    head_id = (np.cumsum(is_head) - 1).astype(np.int32)
    tid = np.empty(n, np.int32)
    depth = np.empty(n, np.int32)
    for b0 in range(0, n, block):
        b1 = min(n, b0 + block)
        p = pred[b0:b1].astype(np.int64)
        local = np.arange(b1 - b0)
        inside = p >= b0
        # Terminals (heads, or preds in earlier blocks) point at themselves.
        ptr = np.where(inside, p - b0, local)
        ext = (~inside) & (p >= 0)
        base_tid = np.where(ext, tid[np.where(ext, p, 0)], head_id[b0:b1])
        base_depth = np.where(ext, depth[np.where(ext, p, 0)] + 1, 0)
        d = inside.astype(np.int32)
        while True:
            up = ptr[ptr]
            if np.array_equal(up, ptr):
                break
            d += d[ptr]
            ptr = up
        tid[b0:b1] = base_tid[ptr]
        depth[b0:b1] = base_depth[ptr] + d
    sizes = np.bincount(tid, minlength=int(is_head.sum()))
    starts = np.zeros(len(sizes) + 1, np.int64)
    np.cumsum(sizes, out=starts[1:])
    order = np.empty(n, np.int64)
    order[starts[tid] + depth] = np.arange(n)
    return tid, order, starts
