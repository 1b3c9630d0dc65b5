"""Repair of short rotation flips in a solved take.

The solver networks estimate every frame on its own. On poses far from their
training data (a somersault's tuck, a handstand) a joint's twist or a child's
estimate can jump for a few frames: the local rotation turns by 100-180 degrees
and back, which no real joint does at 120 Hz. Such a spike is found per joint as
a frame whose rotation is far from the temporal median of its neighbourhood (a
median keeps genuine fast ramps intact and removes spikes shorter than half its
window), and is replaced by the slerp between the nearest sound frames on each
side. A deviation alone is not enough (a quick wave of the hand is one too): the
run of deviating frames must also hold a turn faster than any joint turns, the
jump into or out of a flip. The marker refinement that follows the IK then fits the
repaired pose to the markers. Classic solvers offer the same "flip filter".

A joint with no marker on it or below it (the toes of the CMU 41-marker layout) has
only the network's guess, which the refinement cannot correct: after it, any step of
such a joint faster than a joint turns is smoothed over (``limit_turns``), whatever the
median says (CMU 85_02's right toe turned 47 degrees in one frame and 37 back, 27 from
its window's median).
"""

import numpy as np

from ..body.rotations import angle_deg, continuous_quaternions, slerp, unit

WINDOW_S = 0.35  # median window: spikes up to ~20 frames at 120 Hz are found
MAX_DEVIATION_DEG = 30.0  # a frame this far from its window's median may be a spike...
MAX_TURN_DEG_S = 2400.0  # ...if its run holds a turn faster than joints turn (20 deg per 120 Hz frame)


def find_spikes(q: np.ndarray, frame_rate: float, max_deviation_deg: float = MAX_DEVIATION_DEG,
                window_s: float = WINDOW_S, max_turn_deg_s: float = MAX_TURN_DEG_S) -> np.ndarray:
    """bool [T, J]: frames whose joint rotation is a spike (see module docstring)."""
    T = len(q)
    window = max(3, int(round(window_s * frame_rate)) | 1)
    if T < window:
        return np.zeros(q.shape[:2], bool)
    q = continuous_quaternions(unit(np.asarray(q, dtype=np.float64)))
    turn = np.zeros(q.shape[:2])
    turn[1:] = angle_deg(q[1:], q[:-1]) * frame_rate
    # a frame's speed test covers the step into it and the step out of it
    fast = (turn > max_turn_deg_s) | (np.concatenate([turn[1:], np.zeros((1,) + turn.shape[1:])]) > max_turn_deg_s)
    far = np.zeros(fast.shape, bool)
    for j in np.flatnonzero(fast.any(0)):  # a joint that never turns fast has no spike: no median
        far[:, j] = _far_around(q[:, j], fast[:, j], window, max_deviation_deg)
    # keep the runs of deviating frames (per joint) that hold a fast step
    run = np.cumsum(np.concatenate([far[:1], far[1:] & ~far[:-1]]), axis=0) * far  # run ids, 0 = not far
    J = far.shape[1]
    ids = run + np.arange(J) * (T + 1)
    hit = np.zeros(J * (T + 1), bool)
    hit[ids[far & fast]] = True
    return far & hit[ids]


def _far_around(q: np.ndarray, fast: np.ndarray, window: int, max_deviation_deg: float) -> np.ndarray:
    """bool [T]: frames of one joint (quaternions q [T, 4]) further than ``max_deviation_deg``
    from their window's median, exact on every run of such frames that holds a ``fast`` frame
    and False elsewhere: the medians are taken only around the fast frames, widened until
    each such run's ends are read (the whole take's medians were most of the flip repair)."""
    T, r = len(q), window // 2
    far = np.zeros(T, bool)
    known = np.zeros(T, bool)
    todo = _widen(fast, window)
    while todo.any():
        at = np.flatnonzero(todo)
        win = np.clip(at[:, None] + np.arange(-r, r + 1), 0, T - 1)  # edges repeated, as median_rotations
        far[at] = angle_deg(q[at], unit(np.median(q[win], axis=1))) > max_deviation_deg
        known |= todo
        # a run holding a fast frame must end on read frames on both sides
        starts = np.flatnonzero(far & ~np.concatenate([[False], far[:-1]]))
        ends = np.flatnonzero(far & ~np.concatenate([far[1:], [False]]))
        held = np.add.reduceat(fast & far, starts) > 0 if len(starts) else np.zeros(0, bool)
        edge = np.zeros(T, bool)
        for a, b in zip(starts[held], ends[held]):
            if a > 0 and not known[a - 1]:
                edge[a - 1] = True
            if b < T - 1 and not known[b + 1]:
                edge[b + 1] = True
        todo = _widen(edge, window) & ~known
    return far


def _widen(mask: np.ndarray, width: int) -> np.ndarray:
    """bool [T]: frames within ``width`` of a ``mask`` frame."""
    c = np.concatenate([[0], np.cumsum(mask)])
    t = np.arange(len(mask))
    return c[np.minimum(t + width + 1, len(mask))] - c[np.maximum(t - width, 0)] > 0


def repair_spikes(q: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Quaternions [T, J, 4] with each joint's ``bad`` frames replaced by the slerp between
    its nearest sound frames before and after (held at the take's ends)."""
    q = unit(np.asarray(q, dtype=np.float64))
    T, J = bad.shape
    out = q.copy()
    t = np.arange(T)
    for j in np.flatnonzero(bad.any(0)):
        good = np.flatnonzero(~bad[:, j])
        if len(good) == 0:
            continue
        k = np.searchsorted(good, t)
        lo = good[np.clip(k - 1, 0, len(good) - 1)]
        hi = good[np.clip(k, 0, len(good) - 1)]
        lo = np.where(t < good[0], hi, lo)
        hi = np.where(t > good[-1], lo, hi)
        frac = np.where(hi > lo, (t - lo) / np.maximum(hi - lo, 1), 0.0)
        sel = bad[:, j]
        out[sel, j] = slerp(q[lo[sel], j], q[hi[sel], j], frac[sel])
    return out


def limit_turns(q: np.ndarray, joints: np.ndarray, frame_rate: float,
                max_turn_deg_s: float = MAX_TURN_DEG_S, passes: int = 4) -> np.ndarray:
    """Quaternions [T, J, 4] where, for the ``joints`` (bool [J]), both frames of every step
    faster than ``max_turn_deg_s`` are replaced by the slerp of the sound frames around them;
    repeated (a repair can leave a fast step at its edges, then the span widens)."""
    q = continuous_quaternions(unit(np.asarray(q, dtype=np.float64)))
    joints = np.asarray(joints, bool)
    if len(q) < 3 or not joints.any():
        return q
    for _ in range(passes):
        turn = angle_deg(q[1:], q[:-1]) * frame_rate
        fast = (turn > max_turn_deg_s) & joints[None]
        if not fast.any():
            break
        bad = np.zeros(q.shape[:2], bool)
        bad[1:] |= fast
        bad[:-1] |= fast
        q = continuous_quaternions(repair_spikes(q, bad))
    return q


def unobserved_joints(parents, marker_joints) -> np.ndarray:
    """bool [J]: joints with no marker on them or on any joint below them."""
    seen = np.zeros(len(parents), bool)
    for j in set(int(j) for j in marker_joints):
        while j >= 0 and not seen[j]:
            seen[j] = True
            j = int(parents[j])
    return ~seen
