"""Per-point key arrays for Blender fcurves, computed without bpy.

Location keys go only where a point was measured (gaps stay unkeyed) and a
stepped visibility channel hides the point over its gaps, so the viewport
shows gaps as gaps rather than interpolated ghosts.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import RomoError
from .capture import Capture


@dataclass
class PointKeys:
    frames: np.ndarray  # float32 [k], scene frames of measured samples
    location: np.ndarray  # float32 [k, 3], scene units
    hide_frames: np.ndarray  # float32 [m], frames where visibility changes
    hide_values: np.ndarray  # float32 [m], 1 = hidden from that frame on


def scene_frames(capture: Capture, scene_fps: float = None, start: float = None) -> np.ndarray:
    """Scene frame of each capture row; retimed when the scene keeps its own rate."""
    start = capture.first_frame if start is None else start
    step = 1.0 if not scene_fps else scene_fps / capture.frame_rate
    return (start + np.arange(capture.n_frames) * step).astype(np.float32)


def point_keys(capture: Capture, column: int, frames: np.ndarray, scale: float = 1.0,
               visible: np.ndarray = None, by_point: np.ndarray = None) -> PointKeys:
    """Keys of one point. When looping over many, pass ``visible`` (Capture.visible.T)
    and ``by_point`` (positions_by_point): contiguous per-point rows gather 10x faster."""
    vis = capture.visible[:, column] if visible is None else visible[column]
    pos = capture.positions[:, column] if by_point is None else by_point[column]
    changes = np.flatnonzero(np.diff(vis.astype(np.int8))) + 1
    idx = np.concatenate([[0], changes]) if vis.size else np.zeros(0, np.int64)
    return PointKeys(
        frames=frames[vis],
        location=(pos[vis] * scale).astype(np.float32),
        hide_frames=frames[idx],
        hide_values=(~vis[idx]).astype(np.float32),
    )


def positions_by_point(capture: Capture) -> np.ndarray:
    """[points, frames, 3] contiguous copy of the positions (one pass, for per-point loops)."""
    return np.ascontiguousarray(capture.positions.transpose(1, 0, 2))


def interleave(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    """[f0, v0, f1, v1, ...] as foreach_set('co') wants it."""
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    return co


def rate_to_fps(rate: float):
    """Blender's (fps, fps_base) for a capture rate: fps is an int, fps_base corrects it."""
    if not np.isfinite(rate) or rate <= 0:
        raise RomoError(f"frame rate must be positive, got {rate}")
    fps = max(1, int(round(rate)))
    return fps, fps / rate
