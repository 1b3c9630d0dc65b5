"""The tracklet stage as it was before issue 21's tracklet work, for the bench's baseline row
(``tracklet_today_s``) and the tests that hold the new path to it: every candidate edge of
adjacent frames built with its feature distance and matched in one greedy pass over the take,
the label velocities over the whole take at once (row gathers), the per-frame argmax on one
thread. The same tracklets, bit for bit (tests/tracking/test_tracklet_stage.py)."""

from contextlib import contextmanager

import numpy as np

from ...constants import REFERENCE_RATE
from ...tracking import graph, votes


def match_adjacent(nodes, src_pos, radius, scale, cosine, lambda_fet, th_fet):
    """graph._match_adjacent before: all of the take's edges at once (~1 GB for 10 minutes)."""
    n = len(nodes)
    succ = np.full(n, -1, np.int32)
    pred = np.full(n, -1, np.int32)
    grid = graph.FrameGrid(nodes.frame, src_pos, nodes.frame, nodes.pos, 1, radius)
    i, j, w = graph._weighted_edges(nodes, grid, scale, cosine, lambda_fet, th_fet)
    won = graph.greedy_matching(i, j, graph.sortable_key(w), n, n)
    succ[i[won]] = j[won]
    pred[j[won]] = i[won]
    return succ, pred


def label_velocities(nodes, labels, frame_rate, back=3):
    """graph.label_velocities before (same values)."""
    prev = graph.label_predecessors(nodes, labels)
    has = prev >= 0
    pp = np.where(has, prev, 0)
    step = np.zeros_like(nodes.pos)
    step[has] = nodes.pos[has] - nodes.pos[prev[has]]
    jump = np.linalg.norm(step - step[pp], axis=1)
    steady = has & (prev[pp] >= 0) & (jump <= graph.MAX_STEP_CHANGE * (REFERENCE_RATE / frame_rate) ** 2)
    velocity = np.where(steady[:, None], step, 0.0).astype(np.float32)
    found = steady.copy()
    src = prev
    for _ in range(back):
        ok = ~found & (src >= 0)
        cand = np.where(ok, src, 0)
        ok &= steady[cand]
        velocity[ok] = step[cand[ok]]
        found |= ok
        src = np.where(src >= 0, prev[np.maximum(src, 0)], -1)
    return velocity


@contextmanager
def previous_tracklets():
    """The tracklet stage's path before, inside the block; today's restored after."""
    saved = graph._match_adjacent, graph.label_velocities, votes.ARGMAX_THREADS
    graph._match_adjacent, graph.label_velocities, votes.ARGMAX_THREADS = match_adjacent, label_velocities, 1
    try:
        yield
    finally:
        graph._match_adjacent, graph.label_velocities, votes.ARGMAX_THREADS = saved
