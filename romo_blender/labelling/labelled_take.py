"""From per-point label assignments to a labelled capture in layout order.

The labelling stage says, for every visible point of every frame, which layout
marker it is (or null). This module turns that into the capture the artist and
the solver see: one column per layout marker, gaps where the marker was not
found, plus the points assigned to null as their own capture.
"""

from dataclasses import dataclass, replace

import numpy as np

from ..errors import RomoError
from ..io.capture import Capture

NULL = -1


@dataclass
class LabelledTake:
    markers: Capture  # one column per layout marker, named by the layout
    unlabelled: Capture  # the raw columns that were null in at least one frame, null samples only
    confidence: np.ndarray  # float32 [frames, markers], NaN where the marker is missing
    source_column: np.ndarray  # int64 [frames, markers], raw column used, -1 where missing


def assemble(raw: Capture, labels: np.ndarray, marker_names, confidence=None) -> LabelledTake:
    """labels: int [frames, raw points], marker index or -1 (null); ignored where raw is missing.

    Each marker may be used once per frame; a repeated assignment is a caller bug.
    """
    labels = np.asarray(labels)
    if labels.shape != raw.positions.shape[:2]:
        raise RomoError(f"labels shape {labels.shape} does not match the take {raw.positions.shape[:2]}")
    n_markers = len(marker_names)
    if labels.size and labels.max() >= n_markers:
        raise RomoError(f"label index {int(labels.max())} outside the layout's {n_markers} markers")
    vis = raw.visible
    T = raw.n_frames
    lab = np.where(vis, labels, NULL)
    t_idx, p_idx = np.nonzero(lab >= 0)
    m_idx = lab[t_idx, p_idx]
    flat = t_idx * n_markers + m_idx
    if len(np.unique(flat)) != len(flat):
        raise RomoError("a marker label is assigned to two points in one frame")
    pos = np.full((T, n_markers, 3), np.nan, dtype=np.float32)
    pos[t_idx, m_idx] = raw.positions[t_idx, p_idx]
    src = np.full((T, n_markers), -1, dtype=np.int64)
    src[t_idx, m_idx] = p_idx
    conf = np.full((T, n_markers), np.nan, dtype=np.float32)
    if confidence is not None:
        conf[t_idx, m_idx] = np.asarray(confidence, dtype=np.float32)[t_idx, p_idx]
    res = None
    if raw.residuals is not None:
        res = np.full((T, n_markers), np.nan, dtype=np.float32)
        res[t_idx, m_idx] = raw.residuals[t_idx, p_idx]
    markers = Capture(pos, list(marker_names), raw.frame_rate, residuals=res,
                      first_frame=raw.first_frame, source_units=raw.source_units,
                      source_axes=raw.source_axes, name=f"{raw.name}_labelled" if raw.name else "labelled")
    null = vis & (lab == NULL)
    cols = np.flatnonzero(null.any(axis=0))
    rest = raw.select_points(cols)
    rest = replace(rest, positions=np.where(null[:, cols, None], rest.positions, np.nan).astype(np.float32),
                   labels=[f"*{c}" for c in cols], subjects=[""] * len(cols),
                   residuals=None if rest.residuals is None else np.where(null[:, cols], rest.residuals, np.nan),
                   name=f"{raw.name}_unlabelled" if raw.name else "unlabelled")
    return LabelledTake(markers, rest, conf, src)


def with_unlabelled(markers: Capture, unlabelled: Capture) -> Capture:
    """Labelled markers followed by the unlabelled points as ``*N``: what a labelled C3D holds."""
    if unlabelled.n_points == 0:
        return markers
    return Capture(np.concatenate([markers.positions, unlabelled.positions], axis=1),
                   markers.labels + [f"*{i}" for i in range(unlabelled.n_points)], markers.frame_rate,
                   first_frame=markers.first_frame, source_units=markers.source_units,
                   source_axes=markers.source_axes, name=markers.name)


def drop_unsure(labels: np.ndarray, confidence: np.ndarray, threshold: float) -> np.ndarray:
    """Labels whose confidence is below ``threshold`` become null (the artist fixes them)."""
    if not 0.0 <= threshold <= 1.0:
        raise RomoError(f"null threshold must be in 0..1, got {threshold}")
    unsure = np.nan_to_num(np.asarray(confidence, dtype=np.float32), nan=0.0) < threshold
    return np.where(unsure, NULL, labels).astype(labels.dtype)


DEFAULT_NULL_THRESHOLD = 0.1
