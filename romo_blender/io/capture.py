"""The capture: the typed value every stage passes on.

Positions are float32 metres in Blender's frame (Z up, right-handed), NaN where
a point is missing. Labels may be empty or ``*N`` for unlabelled trajectories.
"""

from dataclasses import dataclass, field, replace
from typing import List, Optional, Tuple

import numpy as np

from ..errors import RomoError

UNLABELLED_PREFIX = "*"


def is_unlabelled(label: str) -> bool:
    """True for the tracker's anonymous trajectories (``*12``) and blank labels."""
    return (not label) or label.startswith(UNLABELLED_PREFIX)


@dataclass
class FrameCloud:
    """The visible points of one frame, unordered, with their source columns."""

    points: np.ndarray  # float32 [n, 3]
    indices: np.ndarray  # int64 [n], column in Capture.positions


@dataclass
class Capture:
    positions: np.ndarray  # float32 [frames, points, 3], metres, NaN = missing
    labels: List[str]  # per point, subject prefix removed
    frame_rate: float
    subjects: List[str] = field(default_factory=list)  # per point, "" if none
    residuals: Optional[np.ndarray] = None  # float32 [frames, points], NaN = missing
    filled: Optional[np.ndarray] = None  # bool [frames, points]: gap-filled, not measured
    first_frame: int = 1  # C3D frame number of row 0
    source_units: str = "m"
    source_axes: Tuple[str, str] = ("+X", "+Z")  # POINT:X_SCREEN, POINT:Y_SCREEN as read
    name: str = ""
    frames_declared: Optional[int] = None  # the file header's frame count, when read from a file

    def __post_init__(self):
        pos = np.asarray(self.positions, dtype=np.float32)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise RomoError(f"positions must be [frames, points, 3], got shape {pos.shape}")
        self.positions = pos
        n = pos.shape[1]
        self.labels = [str(s) for s in self.labels]
        if len(self.labels) != n:
            raise RomoError(f"{len(self.labels)} labels for {n} points")
        if not self.subjects:
            self.subjects = [""] * n
        if len(self.subjects) != n:
            raise RomoError(f"{len(self.subjects)} subject names for {n} points")
        if not np.isfinite(self.frame_rate) or self.frame_rate <= 0:
            raise RomoError(f"frame rate must be positive, got {self.frame_rate}")
        self.frame_rate = float(self.frame_rate)
        # A point is missing as a whole: one NaN coordinate hides the sample.
        missing = ~np.isfinite(pos.sum(axis=2))
        if missing.any():
            pos[missing] = np.nan
        for name in ("residuals", "filled"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != pos.shape[:2]:
                raise RomoError(f"{name} shape {arr.shape} does not match {pos.shape[:2]}")

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_points(self) -> int:
        return self.positions.shape[1]

    @property
    def visible(self) -> np.ndarray:
        """bool [frames, points]: the sample was measured (or filled)."""
        return ~np.isnan(self.positions[..., 0])

    @property
    def truncated(self) -> bool:
        """The file held fewer frames than its header declared (read with allow_truncated)."""
        return self.frames_declared is not None and self.frames_declared > self.n_frames

    def truncation_note(self) -> Optional[str]:
        """The warning line's reason for a truncated take, None for a whole one."""
        from .c3d_numpy import truncation_message
        return truncation_message(self.frames_declared, self.n_frames) if self.truncated else None

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.frame_rate

    def missing_fraction(self) -> float:
        if self.positions.size == 0:
            return 0.0
        return float(1.0 - self.visible.mean())

    def full_labels(self) -> List[str]:
        """Labels with their subject prefix restored (``Male:LFHD``), as written to C3D."""
        return [f"{s}:{l}" if s else l for s, l in zip(self.subjects, self.labels)]

    def frame_cloud(self, t: int) -> FrameCloud:
        if not 0 <= t < self.n_frames:
            raise RomoError(f"frame {t} outside 0..{self.n_frames - 1}")
        idx = np.flatnonzero(~np.isnan(self.positions[t, :, 0]))
        return FrameCloud(self.positions[t, idx], idx)

    def select_points(self, columns) -> "Capture":
        """A capture holding only the given point columns (in that order)."""
        cols = np.asarray(columns, dtype=np.int64)
        return replace(
            self,
            positions=self.positions[:, cols],
            labels=[self.labels[i] for i in cols],
            subjects=[self.subjects[i] for i in cols],
            residuals=None if self.residuals is None else self.residuals[:, cols],
            filled=None if self.filled is None else self.filled[:, cols],
        )

    def select_frames(self, start: int, end: int) -> "Capture":
        """A capture holding only frames start..end-1 (their C3D frame numbers kept)."""
        return replace(
            self,
            positions=self.positions[start:end],
            residuals=None if self.residuals is None else self.residuals[start:end],
            filled=None if self.filled is None else self.filled[start:end],
            first_frame=self.first_frame + start,
            frames_declared=None,
        )


def duplicate_columns(capture: Capture, radius: float = 1e-4, share: float = 0.9,
                      sample: int = 500) -> List[tuple]:
    """(column, earlier column it repeats, share of its frames) for every point that lies
    within ``radius`` m of an earlier column in at least ``share`` of the frames where both
    are seen: a marker exported twice (HDM05's *0..*2 repeat LFHD, CLAV, LFWT). Checked on
    ``sample`` evenly spaced frames."""
    pos = np.asarray(capture.positions)
    if capture.n_frames == 0 or capture.n_points < 2:
        return []
    rows = np.unique(np.linspace(0, capture.n_frames - 1, min(sample, capture.n_frames)).astype(int))
    x = pos[rows]
    out = []
    for c in range(1, capture.n_points):
        with np.errstate(over="ignore", invalid="ignore"):  # a damaged file's huge values
            d = np.linalg.norm(x[:, :c] - x[:, c:c + 1], axis=-1)  # [F, c]
        seen = np.isfinite(d)
        both = seen.sum(0)
        same = ((d < radius) & seen).sum(0) / np.maximum(both, 1)
        k = int(np.argmax(same))
        if both[k] and same[k] >= share:
            out.append((c, k, float(same[k])))
    return out
