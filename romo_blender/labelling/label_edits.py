"""The artist's label corrections, as edits of the per-point label array.

``labels`` is int [frames, raw points]: the layout marker each raw sample is
(-1 null). Every edit returns new labels and records what the artist decided
in ``fixes`` (same shape, ``FIX_NONE`` where nothing was decided), which the
re-label step honours as hard constraints, so one fix repairs every frame its
tracklet spans. A label stays unique per frame: giving a label to a point takes
it away from whichever point held it in that frame.
"""

from dataclasses import dataclass
from typing import List

import numpy as np

from ..constants import UNSURE
from ..errors import RomoError
from ..tracking.tracklets import FIX_NONE

NULL = -1


def new_fixes(shape) -> np.ndarray:
    return np.full(shape, FIX_NONE, dtype=np.int32)


def _check(labels, fixes, visible):
    if labels.shape != fixes.shape or labels.shape != visible.shape:
        raise RomoError(f"labels {labels.shape}, fixes {fixes.shape} and visibility "
                        f"{visible.shape} must have the same shape")


def visible_run(visible: np.ndarray, frame: int, column: int) -> np.ndarray:
    """bool [frames]: the unbroken stretch of frames around ``frame`` where the column is seen."""
    vis = visible[:, column]
    out = np.zeros(len(vis), dtype=bool)
    if not (0 <= frame < len(vis)) or not vis[frame]:
        return out
    a = frame
    while a > 0 and vis[a - 1]:
        a -= 1
    b = frame
    while b + 1 < len(vis) and vis[b + 1]:
        b += 1
    out[a:b + 1] = True
    return out


def span(visible, frame: int, column: int, mode: str, tracklet_ids=None) -> np.ndarray:
    """Frames an edit applies to: WHOLE (its tracklet, else its visible run),
    FORWARD / BACKWARD (that, from the current frame on / up to it)."""
    if mode not in ("WHOLE", "FORWARD", "BACKWARD"):
        raise RomoError(f"mode must be WHOLE, FORWARD or BACKWARD, got {mode!r}")
    if tracklet_ids is not None and tracklet_ids[frame, column] >= 0:
        sel = tracklet_ids[:, column] == tracklet_ids[frame, column]
    else:
        sel = visible_run(visible, frame, column)
    t = np.arange(len(sel))
    if mode == "FORWARD":
        sel &= t >= frame
    elif mode == "BACKWARD":
        sel &= t <= frame
    return sel


def assign(labels, fixes, visible, column: int, label: int, frames: np.ndarray):
    """Raw ``column`` is ``label`` (or null with -1) on ``frames`` where it is seen."""
    _check(labels, fixes, visible)
    labels, fixes = labels.copy(), fixes.copy()
    sel = frames & visible[:, column]
    if label >= 0:
        # The label leaves any other point holding it in those frames.
        taken = (labels == label) & sel[:, None]
        taken[:, column] = False
        labels[taken] = NULL
        fixes[taken] = NULL
    labels[sel, column] = label
    fixes[sel, column] = label
    return labels, fixes


def column_of(labels, frame: int, label: int) -> int:
    """The raw column holding ``label`` at ``frame``, or -1."""
    hit = np.flatnonzero(labels[frame] == label)
    return int(hit[0]) if len(hit) else -1


def swap(labels, fixes, visible, label_a: int, label_b: int, from_frame: int):
    """Labels a and b trade places from ``from_frame`` to the end, as trackers' swap tool."""
    _check(labels, fixes, visible)
    if label_a == label_b or min(label_a, label_b) < 0:
        raise RomoError("swap needs two different labelled markers")
    labels, fixes = labels.copy(), fixes.copy()
    later = np.zeros(labels.shape, dtype=bool)
    later[from_frame:] = True
    is_a = later & (labels == label_a)
    is_b = later & (labels == label_b)
    labels[is_a], labels[is_b] = label_b, label_a
    fixes[is_a & visible], fixes[is_b & visible] = label_b, label_a
    return labels, fixes


@dataclass
class LabelStats:
    name: str
    present_percent: float  # samples where the marker was found
    mean_confidence: float  # over present samples, NaN if never found
    problem_frames: np.ndarray  # frame indices: missing after being seen, or low confidence


def label_stats(labels, confidence, names: List[str], low: float = UNSURE) -> List[LabelStats]:
    """Per layout marker: how present and how sure, and where to look."""
    out = []
    T = labels.shape[0]
    for m, name in enumerate(names):
        hit = labels == m
        present = hit.any(axis=1)
        conf = np.where(hit, confidence, np.nan)
        per_frame = np.nanmax(np.where(hit, conf, -np.inf), axis=1) if T else np.zeros(0)
        per_frame = np.where(present, per_frame, np.nan)
        seen = np.flatnonzero(present)
        gaps = np.zeros(T, dtype=bool)
        if len(seen):
            gaps[seen[0]:seen[-1] + 1] = ~present[seen[0]:seen[-1] + 1]
        problems = gaps | (present & (per_frame < low))
        # A problem is where a bad stretch starts, so "next problem" jumps between stretches.
        starts = np.flatnonzero(problems & ~np.concatenate([[False], problems[:-1]]))
        out.append(LabelStats(name, 100.0 * present.mean() if T else 0.0,
                              float(np.nanmean(per_frame)) if present.any() else float("nan"), starts))
    return out


def next_problem(stats: LabelStats, frame: int) -> int:
    """The first problem frame after ``frame`` (wrapping to the first), or -1."""
    frames = stats.problem_frames
    if len(frames) == 0:
        return -1
    later = frames[frames > frame]
    return int(later[0] if len(later) else frames[0])
