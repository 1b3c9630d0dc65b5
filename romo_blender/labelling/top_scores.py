"""A take's per-point label probabilities as the labelling keeps them: each point's ``TOP_K``
most probable labels and its null probability, float16, in place of every label's.

A point's Sinkhorn row puts nearly all of its mass on a few labels (beyond the 8th, 8e-4 at
the 99th percentile on production takes), while the full rows of a 10-minute take (72,000
frames x 90 points x 78 columns) held 1.0 GB. Stored this way they hold 0.17 GB. The
tracklet stage reads rows back dense (``take``: the other labels 0), a block at a time; on
generated production, grab and cmu41 takes it gave the same tracklet labels with 4, 8 or 12
labels kept as with all of them. Kept values are the float16 values the full rows held
(labelling.half.to_float16), so every stored probability is as before.
"""

from dataclasses import dataclass

import numpy as np

from .half import to_float16

TOP_K = 8


@dataclass
class TopScores:
    index: np.ndarray  # uint8 [T, P, K]: label column of each kept probability
    value: np.ndarray  # float16 [T, P, K]: its probability (0 absent)
    null: np.ndarray  # float16 [T, P]: the null probability (0 absent)
    n_labels: int  # N: columns 0..N-1 are labels, N is null

    ndim = 3
    dtype = np.dtype(np.float32)  # what ``take`` and ``dense`` return

    @classmethod
    def empty(cls, T: int, P: int, n_labels: int, k: int = TOP_K) -> "TopScores":
        if not 0 < n_labels <= 255:
            raise ValueError(f"TopScores holds 1 to 255 labels, not {n_labels}")
        k = max(1, min(k, n_labels))
        return cls(np.zeros((T, P, k), np.uint8), np.zeros((T, P, k), np.float16),
                   np.zeros((T, P), np.float16), n_labels)

    @classmethod
    def from_dense(cls, scores: np.ndarray, k: int = TOP_K, frames: int = 2048) -> "TopScores":
        """The TopScores of dense scores [T, P, N+1] (``frames`` at a time)."""
        T, P, L = scores.shape
        out = cls.empty(T, P, L - 1, k)
        p = np.tile(np.arange(P), min(frames, T))
        for a in range(0, T, frames):
            n = min(T, a + frames) - a
            out.put(np.repeat(np.arange(a, a + n), P), p[:n * P],
                    np.asarray(scores[a:a + n], np.float32).reshape(n * P, L))
        return out

    @property
    def shape(self):
        return self.null.shape + (self.n_labels + 1,)

    @property
    def nbytes(self) -> int:
        return self.index.nbytes + self.value.nbytes + self.null.nbytes

    def put(self, t: np.ndarray, p: np.ndarray, rows: np.ndarray) -> None:
        """Store rows [n, N+1] (float32 probabilities, null last) at samples (t, p)."""
        half = to_float16(rows)
        k = self.index.shape[2]
        if k < self.n_labels:
            # a non-negative float16's bits (sign cleared: -0 is 0) order as its value, so the
            # top k of the labels are the smallest of 0x7FFF minus them: the same comparisons,
            # ties and selection as on the values in float32, without casting ~80 M entries
            key = np.uint16(0x7FFF) - (half[:, :-1].view(np.uint16) & np.uint16(0x7FFF))
            top = np.argpartition(key, k - 1, axis=1)[:, :k]
        else:
            top = np.broadcast_to(np.arange(k), (len(rows), k))
        self.index[t, p] = top
        self.value[t, p] = np.take_along_axis(half[:, :-1], top, 1)
        self.null[t, p] = half[:, -1]

    def take(self, flat: np.ndarray, axis: int = 0) -> np.ndarray:
        """Dense float32 rows [n, N+1] of the samples ``flat`` (indices into T * P), the
        labels not kept 0: ndarray.take's call, so votes reads either alike."""
        if axis != 0:
            raise ValueError("TopScores.take reads rows (axis 0)")
        T, P, k = self.index.shape
        out = np.zeros((len(flat), self.n_labels + 1), np.float32)
        idx = self.index.reshape(T * P, k).take(flat, axis=0).astype(np.intp)
        np.put_along_axis(out, idx, self.value.reshape(T * P, k).take(flat, axis=0).astype(np.float32), 1)
        out[:, -1] = self.null.reshape(T * P).take(flat)
        return out

    def reshape(self, rows: int, columns: int) -> "_Rows":
        """The scores as the [T * P, N+1] rows the tracklet stage reads (``take``)."""
        n = int(np.prod(self.null.shape))
        rows = n if rows == -1 else rows
        if (rows, columns) != (n, self.n_labels + 1):
            raise ValueError(f"TopScores of shape {self.shape} cannot be read as [{rows}, {columns}]")
        return _Rows(self, (rows, columns))

    def dense(self, frames: np.ndarray) -> np.ndarray:
        """Dense float32 [len(frames), P, N+1] of those frames."""
        P = self.null.shape[1]
        flat = (np.asarray(frames)[:, None] * P + np.arange(P)).ravel()
        return self.take(flat).reshape(len(frames), P, self.n_labels + 1)

    def array(self) -> np.ndarray:
        """The whole take dense, float32 [T, P, N+1] (small takes: tests, inspection)."""
        return self.dense(np.arange(self.null.shape[0]))

    def at(self, t: np.ndarray, p: np.ndarray, column: np.ndarray) -> np.ndarray:
        """float32 probability of ``column`` (N = null) at samples (t, p), 0 where not kept."""
        t, p, column = np.broadcast_arrays(t, p, column)
        kept = self.index[t, p] == column[..., None]
        value = np.where(kept, self.value[t, p].astype(np.float32), 0).sum(-1)
        return np.where(column == self.n_labels, self.null[t, p].astype(np.float32), value)


@dataclass
class _Rows:
    scores: TopScores
    shape: tuple
    ndim = 2
    dtype = TopScores.dtype

    def take(self, flat, axis: int = 0) -> np.ndarray:
        return self.scores.take(flat, axis)
