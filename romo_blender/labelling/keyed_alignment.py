"""The alignment network run on key frames, its rotations slerped between them.

A body's heading moves little from one frame to the next at capture rates (a fast pirouette,
two turns a second, is 6 degrees a frame at 120 Hz), so the frames between two key frames
whose rotations agree take the keys' slerp instead of a network call of their own. Where the
keys disagree (a turn faster than that, the network flipping on one of them, a frame without
points among them) the frames between run the network as every frame did before. The flip
guard and the take's temporal check (``heading_track``) then see every frame as before.
The alignment is a quarter of the labelling networks' time; a key every ``stride`` frames
saves (stride - 1) / stride of it.

Off by default (KEY_RATE_HZ 0, every frame): at 30-60 keys a second the per-frame labels
moved by < 0.04 F1 on validation takes but the tracklet rows by up to 0.14, beyond the rule
fixed before the measurement (README, issue 21). ``label_capture(..., align_key_hz=40)``
and ``eval label --align-key-hz`` run it.
"""

import numpy as np

from ..errors import RomoError
from ..body.rotations import angle_deg, matrix_to_quaternion, quaternion_to_matrix, slerp

KEY_RATE_HZ = 0.0  # key frames a second (0: every frame is one); 40 is stride 3 at 120 Hz
AGREE_DEG = 10.0  # keys further apart than this: the frames between run the network


def key_stride(frame_rate: float, key_rate_hz: float = KEY_RATE_HZ) -> int:
    """Frames from one key frame to the next for a take at ``frame_rate`` (1: every frame)."""
    if not np.isfinite(key_rate_hz) or key_rate_hz < 0:
        raise RomoError(f"the alignment's key frames a second must be 0 (every frame) or more, got {key_rate_hz!r}")
    if not key_rate_hz or not np.isfinite(frame_rate) or frame_rate <= 0:
        return 1
    return max(1, int(round(frame_rate / key_rate_hz)))


def keyed_rotations(align, present: np.ndarray, stride: int, agree_deg: float = AGREE_DEG) -> np.ndarray:
    """Rotations [B, 3, 3] of B consecutive frames. ``align(idx)`` is the network's rotation
    of the frames ``idx`` (SO(3), [len(idx), 3, 3]); ``present`` [B] the frames with points.
    Every ``stride``-th frame (and the last) is a key; the frames between two keys within
    ``agree_deg`` of each other, all of them with points, are slerped, the others aligned."""
    B = len(present)
    if stride <= 1 or B <= 2:
        return np.asarray(align(np.arange(B)), np.float32)
    keys = np.unique(np.append(np.arange(0, B, stride), B - 1))
    R = np.empty((B, 3, 3), np.float32)
    R[keys] = align(keys)
    q = matrix_to_quaternion(R[keys])
    a, b = keys[:-1], keys[1:]
    # a gap is slerped only when its keys agree and none of its frames lacks points
    empty = np.concatenate([[0], np.cumsum(~np.asarray(present, bool))])
    whole = empty[b + 1] - empty[a] == 0
    ok = whole & (angle_deg(q[:-1], q[1:]) <= agree_deg)
    inner = np.concatenate([np.arange(s + 1, e) for s, e in zip(a, b)] or [np.zeros(0, int)]).astype(int)
    gap = np.repeat(np.arange(len(a)), b - a - 1)
    t = (inner - a[gap]) / (b - a)[gap]
    slerped = ok[gap]
    if slerped.any():
        g = gap[slerped]
        R[inner[slerped]] = quaternion_to_matrix(slerp(q[:-1][g], q[1:][g], t[slerped]))
    rest = inner[~slerped]
    if len(rest):
        R[rest] = align(rest)
    return R


def span_rotations(frames: np.ndarray, n_frames: int, stride: int, align, present: np.ndarray) -> np.ndarray:
    """Rotations [len(frames), 3, 3] of consecutive frames of a take of ``n_frames``: its keys
    are the frames at multiples of ``stride`` and its last, whichever chunk labels them, so a
    frame's rotation does not depend on the chunks; the keys just outside ``frames`` that
    bracket its first and last frames are aligned too. ``align(frames)``: the network's
    rotations of take frames; ``present`` [n_frames]: the frames with points."""
    frames = np.asarray(frames)
    lo = frames[0] - frames[0] % stride
    hi = min(n_frames - 1, -(-frames[-1] // stride) * stride)
    span = np.arange(lo, hi + 1)
    R = keyed_rotations(lambda i: align(span[i]), np.asarray(present)[span], stride)
    return R[frames - lo]
