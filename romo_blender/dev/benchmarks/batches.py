"""Synthetic data speed: the training batch source and whole takes (frames per second).

Baseline in the same run: the batch source with one worker thread.
"""

import time

import numpy as np

from ...synth.takes import MotionPool, generate_take, sample_frames


def _rate(fn, frames, repeats):
    best = 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = max(best, frames / (time.perf_counter() - t))
    return best


def run(report, args):
    n = int(getattr(args, "synth_frames", 20000))
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    pool = MotionPool(np.random.default_rng(1))
    sample_frames("production", 1000, rng, pool=pool)
    report["synth_pool_fill_s"] = time.perf_counter() - t
    report["synth_batch_frames_per_s"] = _rate(lambda: sample_frames("production", n, rng, pool=pool), n, 3)
    report["synth_batch_1thread_frames_per_s"] = _rate(
        lambda: sample_frames("production", n, rng, pool=pool, workers=1), n, 3)
    report["synth_take_frames_per_s"] = _rate(lambda: generate_take("production", 1200, seed=7), 1200, 2)
