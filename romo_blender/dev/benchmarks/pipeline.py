"""Labelling, solving and baking speed on a generated production take.

Baselines in the same run: per-frame labelling against labelling through
tracklets; the optimisation solver (baseline_solve) against the hybrid
solver; a keyframe_insert bake of a few bones against the bulk bake.
"""

import time

import numpy as np


def _take(args):
    from ...synth.takes import generate_take
    frames = int(getattr(args, "pipeline_frames", 2400))
    return generate_take("production", n_frames=frames, seed=5, noise="production")


def run(report: dict, args) -> None:
    from ...labelling.labelled_take import assemble
    from ...labelling.networks import label_capture
    from ...body.layouts import load_layout
    from ..evaluation.solve import EVAL_SOLVE
    from ...solving.solve import solve_capture

    layout = load_layout("production")
    take = _take(args)
    raw = take.capture
    T = raw.n_frames
    report["pipeline_take"] = f"{T} frames, {raw.n_points} raw columns, production layout"

    t = time.perf_counter()
    per_frame = label_capture(raw, layout, per_frame=True)
    report["label_per_frame_fps"] = T / (time.perf_counter() - t)
    t = time.perf_counter()
    result = label_capture(raw, layout, per_frame=False)
    report["label_fps"] = T / (time.perf_counter() - t)
    del per_frame

    markers = assemble(raw, result.labels, layout.names, result.confidence).markers
    t = time.perf_counter()
    solved = solve_capture(markers, layout, EVAL_SOLVE)
    report["solve_fps"] = T / (time.perf_counter() - t)
    from ...solving.baseline import fit_take
    n = min(T, 240)  # the optimiser is slow: a slice, reported per frame
    X = solved.markers[:n]
    t = time.perf_counter()
    fit_take(X, np.isfinite(X).all(-1), layout, solved.skeleton)
    report["solve_baseline_fps"] = n / (time.perf_counter() - t)

    bake(report, solved)


def bake(report, solved, naive_bones: int = 3, frames_total: int = 36000):
    from ..blender_session import addon_module, empty_scene
    from ...body.rig import pose_channels, rig_from_skeleton

    armature = addon_module("operators.armature")
    markers = addon_module("operators.markers")
    empty_scene()
    bones = rig_from_skeleton(solved.skeleton)
    loc, quats = pose_channels(bones, solved.root_translation, solved.local_rot)
    # A 5-minute take: the solved motion repeated (bake cost depends on the key count only).
    reps = int(np.ceil(frames_total / len(loc)))
    loc, quats = np.tile(loc, (reps, 1))[:frames_total], np.tile(quats, (reps, 1, 1))[:frames_total]
    frames = np.arange(1, frames_total + 1, dtype=np.float32)
    coll = markers.ensure_collection("bench")
    obj = armature.build_armature("bench", bones, coll)
    t = time.perf_counter()
    armature.bake_pose(obj, bones, frames, loc, quats)
    report["bake_s"] = time.perf_counter() - t
    report["bake_take"] = f"{frames_total} frames x {len(bones)} bones"
    report["bake_keys"] = int(len(frames) * (3 + 4 * len(bones)))
    # Baseline: keyframe_insert per bone and frame, on a few bones and the first
    # 2400 frames (its cost grows faster than linearly), scaled linearly: a lower bound.
    naive = armature.build_armature("naive", bones, coll)
    n = min(len(frames), 2400)
    t = time.perf_counter()
    for j in range(naive_bones):
        pb = naive.pose.bones[bones[j].name]
        for i, f in enumerate(frames[:n]):
            pb.rotation_quaternion = quats[i, j]
            pb.keyframe_insert("rotation_quaternion", frame=float(f))
    naive_s = (time.perf_counter() - t) * len(bones) / naive_bones * len(frames) / n
    report["bake_naive_s"] = naive_s
    report["bake_naive_ratio"] = naive_s / report["bake_s"]
    empty_scene()
