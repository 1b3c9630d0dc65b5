"""Frames of real labelled takes as training batches, beside the generator's.

A real take brings what the generator lacks (a lab's own placement, soft tissue, real poses)
but not the root's rotation that the canonical frame needs: that comes from solving the take
with its own labels (the pelvis's global rotation), so real frames enter the networks exactly
as generated ones do. Each frame is turned by a random yaw, loses a random share of its
markers, gains a few ghosts (a Gaussian at the body's centre with its spread, as the
generator's frame ghosts) and keeps the take's own unlabelled points as ghosts, except those
sitting on a labelled marker (a writer's duplicate, not a ghost).
"""

from dataclasses import dataclass
from typing import List

import numpy as np

from ..errors import RomoError

DUPLICATE_M = 0.005  # an unlabelled point this close to a labelled marker is its copy


@dataclass
class RealFrames:
    markers: np.ndarray  # float32 [F, M, 3] labelled markers in layout order, NaN missing
    extra: np.ndarray  # float32 [F, E, 3] the takes' unlabelled points (ghosts), NaN missing
    root: np.ndarray  # float32 [F, 3, 3] the pelvis's global rotation from the solve
    takes: List[str]

    @property
    def n_frames(self) -> int:
        return self.markers.shape[0]


def file_names(labels, layout, aliases=None, swapped=()) -> List[str]:
    """A file's labels in the layout's names: through ``aliases`` (another lab's naming), then each
    (a, b) of ``swapped`` exchanged (a file that names two markers against anatomy, as
    ``eval label --file-swapped`` scores it); unknown labels stay as they are."""
    from ..body.label_match import marker_name
    names = [marker_name(n, layout, aliases) or n for n in labels]
    for a, b in swapped:
        names = [b if n == a else a if n == b else n for n in names]
    return names


def read_takes(paths, layout, step: int = 2, up_axis: str = "auto", aliases=None, swapped=()) -> RealFrames:
    """Every ``step``-th frame of the labelled takes ``paths`` (layout's names, or ``aliases`` /
    ``swapped`` as ``file_names``; others are ghosts), with the root rotation of a solve on their
    own labels."""
    from ..io.c3d_io import read_c3d
    from ..io.capture import Capture
    from ..solving.params import SolveParams
    from ..body.label_match import marker_name
    from ..solving.gap_fill import capture_markers
    from ..solving.solve import solve_capture
    markers, extras, roots, names = [], [], [], []
    for path in paths:
        cap = read_c3d(path, up_axis=up_axis)
        cap.labels = file_names(cap.labels, layout, aliases, swapped)
        try:
            X, _ = capture_markers(cap, layout)  # layout order, NaN where missing
        except RomoError as exc:
            raise RomoError(str(exc), path) from None
        if np.isnan(X).all():
            raise RomoError(f"no label of layout {layout.name!r} in the file", path)
        others = [i for i, n in enumerate(cap.labels) if marker_name(n, layout) is None]
        E = cap.positions[:, others] if others else np.full((cap.n_frames, 0, 3), np.nan)
        if E.shape[1]:  # a copy of a labelled marker is not a ghost
            d = np.linalg.norm(E[:, :, None] - X[:, None], axis=-1)
            E = np.where((np.nanmin(np.where(np.isnan(d), np.inf, d), axis=2) < DUPLICATE_M)[..., None], np.nan, E)
        labelled = Capture(positions=X, labels=list(layout.names), frame_rate=cap.frame_rate, name=cap.name)
        res = solve_capture(labelled, layout, SolveParams(outlier_distance=0.0))
        keep = slice(None, None, step)
        markers.append(X[keep])
        extras.append(E[keep])
        roots.append(res.global_rot[keep, 0])
        names += [cap.name] * len(X[keep])
    width = max(e.shape[1] for e in extras)
    extras = [np.concatenate([e, np.full((e.shape[0], width - e.shape[1], 3), np.nan)], 1) for e in extras]
    return RealFrames(np.concatenate(markers).astype(np.float32), np.concatenate(extras).astype(np.float32),
                      np.concatenate(roots).astype(np.float32), names)


def sample(frames: RealFrames, n: int, rng: np.random.Generator, max_points: int,
           occlusion=(0.0, 0.12), ghosts: int = 3, jitter_m: float = 0.0015):
    """(points [n, P, 3] world, shuffled; mask [n, P]; labels [n, P] int64: marker, -1 ghost,
    -2 padding; root [n, 3, 3]) for ``n`` random frames, augmented as the module says."""
    f = rng.integers(frames.n_frames, size=n)
    yaw = rng.uniform(0, 2 * np.pi, n)
    c, s = np.cos(yaw), np.sin(yaw)
    Z = np.zeros((n, 3, 3), np.float32)
    Z[:, 0, 0], Z[:, 0, 1], Z[:, 1, 0], Z[:, 1, 1], Z[:, 2, 2] = c, -s, s, c, 1
    X = frames.markers[f] + rng.normal(0, jitter_m, frames.markers[f].shape).astype(np.float32)
    M = X.shape[1]
    X = np.where((rng.random((n, M)) < rng.uniform(*occlusion, (n, 1)))[..., None], np.nan, X)
    body = np.nanmean(frames.markers[f], axis=1)
    spread = np.nanstd(frames.markers[f], axis=1)
    count = rng.integers(0, ghosts + 1, n)
    G = body[:, None] + rng.standard_normal((n, ghosts, 3)).astype(np.float32) * spread[:, None]
    G = np.where((np.arange(ghosts)[None] < count[:, None])[..., None], G, np.nan)
    pts = np.concatenate([X, frames.extra[f], G], 1)
    lab = np.concatenate([np.broadcast_to(np.arange(M), (n, M)),
                          np.full((n, pts.shape[1] - M), -1)], 1)
    valid = np.isfinite(pts).all(-1)
    key = rng.random(valid.shape) + np.where(valid, 0.0, 3.0) + np.where(lab < 0, 1.0, 0.0) * (
        valid.sum(1, keepdims=True) > max_points)  # ghosts go first when the cloud is cut
    order = np.argsort(key, axis=1)[:, :max_points]
    if order.shape[1] < max_points:
        order = np.concatenate([order, np.full((n, max_points - order.shape[1]), -1)], 1)
    rows = np.arange(n)[:, None]
    o = np.maximum(order, 0)
    mask = valid[rows, o] & (order >= 0)
    out = np.where(mask[..., None], pts[rows, o], 0.0)
    out = np.einsum("bij,bpj->bpi", Z, out).astype(np.float32)
    labels = np.where(mask, lab[rows, o], -2).astype(np.int64)
    return out, mask, labels, (Z @ frames.root[f]).astype(np.float32)
