"""C3D read speed and Blender import speed, against a naive keyframe_insert import."""

import os
import time

import numpy as np

from ...io.c3d_io import read_c3d, write_c3d
from ...io.capture import Capture
from ..scratch import scratch_dir


def random_take(frames: int, points: int, rate: float = 120.0, seed: int = 0) -> Capture:
    """Smooth random trajectories around a standing height, about 1% of samples in gaps."""
    rng = np.random.default_rng(seed)
    vel = rng.normal(0, 0.002, (frames, points, 3)).cumsum(axis=0) * 0.02
    pos = rng.uniform([-0.3, -0.3, 0.1], [0.3, 0.3, 1.8], (1, points, 3)) + vel.cumsum(axis=0) * 0.01
    gaps = np.zeros((frames, points), bool)
    for _ in range(int(frames * points * 0.001)):
        t, p = rng.integers(frames), rng.integers(points)
        gaps[t:t + rng.integers(1, 20), p] = True
    pos[gaps] = np.nan
    return Capture(pos.astype(np.float32), [f"M{i:02d}" for i in range(points)], rate,
                   residuals=np.where(gaps, np.nan, 0.5).astype(np.float32), name="bench_take")


def naive_import(bpy, capture: Capture, columns, first_frame: int = 1) -> None:
    """What a first attempt looks like: keyframe_insert per sample."""
    coll = bpy.data.collections.new("naive")
    bpy.context.scene.collection.children.link(coll)
    for col in columns:
        obj = bpy.data.objects.new(f"naive_{col}", None)
        coll.objects.link(obj)
        pos = capture.positions[:, col]
        for t in range(capture.n_frames):
            if not np.isnan(pos[t, 0]):
                obj.location = pos[t]
                obj.keyframe_insert("location", frame=first_frame + t)


def run(report: dict, args) -> None:
    frames = int(args.minutes * 60 * 120)
    capture = random_take(frames, args.points)
    tmp = scratch_dir("romo_bench_")
    path = os.path.join(tmp, "bench_take.c3d")
    write_c3d(capture, path)
    t = time.perf_counter()
    read_c3d(path)
    report["read_s"] = time.perf_counter() - t
    report["take"] = f"{frames} frames x {args.points} points at 120 Hz"

    from ..blender_session import empty_scene, enable_source_tree, import_bpy
    bpy = import_bpy()
    enable_source_tree()
    times = []
    for _ in range(3):  # the first run also pays one-time start-up costs
        empty_scene()
        t = time.perf_counter()
        result = bpy.ops.romo.import_c3d(filepath=path)
        times.append(time.perf_counter() - t)
        if result != {"FINISHED"}:
            raise RuntimeError(f"import operator returned {result}")
    report["import_cold_s"] = times[0]
    report["import_s"] = float(np.median(times))

    # The naive import runs on a subset of the points (it takes minutes on all)
    # and is scaled by the point count: its cost is linear in samples.
    empty_scene()
    subset = list(range(min(args.naive_points, args.points)))
    t = time.perf_counter()
    naive_import(bpy, capture, subset)
    naive_s = (time.perf_counter() - t) * args.points / len(subset)
    report["import_naive_s"] = naive_s
    report["import_naive_note"] = f"measured on {len(subset)} of {args.points} points, scaled"
    report["import_naive_ratio"] = naive_s / report["import_s"]
    empty_scene()
