"""A take's .blend opened in bpy, timed and checked against its C3D files:

    python -m romo_blender.dev.scene_check TAKE.blend --raw TAKE.c3d [--labelled TAKE.labelled.c3d]

Prints the time to open the file, a frame change (best of 5 rounds of 60 frames spread over
the take) and a compressed save of a copy, the session's peak memory, and, at the first,
middle and last frame and a gap frame, the largest distance between each marker's evaluated
world position and the C3D's sample (raw points against ``--raw``; labelled and unlabelled
markers against ``--labelled``), and whether every marker is hidden exactly where the C3D
has no sample. Works for files from before point caches too (keyed markers).
"""

import argparse
import json
import os
import resource
import sys
import time

import numpy as np

from ..errors import RomoError
from ..io.c3d_io import read_c3d
from .blender_session import addon_module, import_bpy
from .scratch import scratch_dir


def stage_markers(bpy, role):
    coll = next(c for c in bpy.data.collections if c.get("romo_role") == role)
    return sorted((o for o in coll.objects if "romo_column" in o), key=lambda o: o["romo_column"])


def gap_row(capture) -> int:
    """The first row where a column is missing between two of its samples (0 if none)."""
    vis = capture.visible
    inner = ~vis & (np.cumsum(vis, 0) > 0) & (np.cumsum(vis[::-1], 0)[::-1] > 0)
    rows = np.flatnonzero(inner.any(axis=1))
    return int(rows[0]) if len(rows) else 0


def compare(bpy, groups, rows, first_frame):
    """(largest distance in metres, hidden exactly at the gaps) of (objects, capture) groups."""
    scene = bpy.context.scene
    worst, hidden_ok = 0.0, True
    for t in rows:
        scene.frame_set(int(first_frame + t))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for objects, capture in groups:
            got = np.array([o.evaluated_get(depsgraph).matrix_world.translation for o in objects])
            seen = capture.visible[t]
            if seen.any():
                worst = max(worst, float(np.abs(got[seen] - capture.positions[t][seen]).max()))
            hidden_ok &= bool((np.array([o.hide_viewport for o in objects]) == ~seen).all())
    return worst, hidden_ok


def frame_change_ms(scene, rounds=5, frames=60) -> float:
    span = scene.frame_end - scene.frame_start + 1
    best = float("inf")
    for r in range(rounds):
        t = time.perf_counter()
        for i in range(frames):
            scene.frame_set(scene.frame_start + (i * 7919 + r * 13) % span)
        best = min(best, (time.perf_counter() - t) / frames)
    return 1000 * best


def check(blend, raw_path, labelled_path=None) -> dict:
    bpy = import_bpy()
    addon_module("operators")  # the add-on enabled: its handlers check the point caches on open
    raw = read_c3d(raw_path)
    t = time.perf_counter()
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(blend))
    report = {"blend": blend, "open_s": round(time.perf_counter() - t, 2)}
    scene = bpy.context.scene
    groups = [(stage_markers(bpy, "raw"), raw)]
    if labelled_path:
        lab = read_c3d(labelled_path)
        markers = stage_markers(bpy, "labelled")
        n = len(markers)
        groups += [(markers, lab.select_points(range(n))),
                   (stage_markers(bpy, "unlabelled"), lab.select_points(range(n, lab.n_points)))]
    last = raw.n_frames - 1
    rows = sorted({0, last // 2, last} | {gap_row(c) for _, c in groups})
    report["rows"] = rows
    report["max_distance_m"], report["hidden_at_gaps"] = compare(bpy, groups, rows, scene.frame_start)
    report["frame_change_ms"] = round(frame_change_ms(scene), 2)
    copy = os.path.join(scratch_dir("romo_scene_check_"), "copy.blend")
    t = time.perf_counter()
    bpy.ops.wm.save_as_mainfile(filepath=copy, copy=True, compress=True)
    report["compressed_save_s"] = round(time.perf_counter() - t, 2)
    report["compressed_mb"] = round(os.path.getsize(copy) / 1e6, 1)
    report["peak_memory_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m romo_blender.dev.scene_check", description=__doc__.splitlines()[0])
    p.add_argument("blend")
    p.add_argument("--raw", required=True, help="the take's input C3D")
    p.add_argument("--labelled", help="its labelled C3D (process's output)")
    args = p.parse_args(argv)
    try:
        for path in (args.blend, args.raw, args.labelled):
            if path and not os.path.isfile(path):
                raise RomoError("file not found", path)
        print(json.dumps(check(args.blend, args.raw, args.labelled)))
    except RomoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
