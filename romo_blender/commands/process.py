"""``process IN.c3d... -o OUTDIR``: the whole job on takes, without opening Blender.

Per take: read -> label (networks + tracklets) -> solve -> write
``<take>.labelled.c3d``, ``<take>.bvh`` and ``<take>.report.json``; with
``--blend`` also the Blender scene (raw and labelled markers, solved armature)
as ``<take>.blend``. Many takes run in parallel with ``-j N``; a take that fails
prints one error line and the others still complete (exit status 2 if any failed).
"""

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

from ..errors import RomoError, stdout_to_stderr
from ..labelling.labelled_take import DEFAULT_NULL_THRESHOLD
from ..solving.solve import OUTLIER_M

HELP = "label and solve C3D takes: labelled C3D, BVH, a JSON report, optionally a .blend"


def add_arguments(p):
    p.add_argument("inputs", nargs="+", metavar="IN.c3d")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the results")
    p.add_argument("--layout", default="production", help="marker layout name or TOML file (default production)")
    p.add_argument("--per-frame", action="store_true", help="label each frame alone (no tracklets)")
    p.add_argument("--no-solve", action="store_true", help="stop after labelling")
    p.add_argument("--blend", action="store_true", help="also build and save a .blend per take (needs bpy)")
    p.add_argument("-j", "--jobs", type=int, default=1, help="takes processed in parallel")
    from ..tracking.tracklets import add_tracklet_arguments
    add_tracklet_arguments(p)
    p.add_argument("--null-threshold", type=float, default=DEFAULT_NULL_THRESHOLD,
                   help="labels less confident than this (0-1) are left unlabelled")
    p.add_argument("--max-fill-gap", type=int, default=60, help="longest gap filled before solving (frames)")
    p.add_argument("--no-flip-repair", action="store_true", help="keep short rotation flips of the solve")
    p.add_argument("--finger-hinges", action="store_true",
                   help="finger joints turn only in their anatomical axes (default: every axis free)")
    p.add_argument("--outlier-distance", type=float, default=OUTLIER_M, metavar="M",
                   help=f"labelled markers further than this (m) from the solve are left out as mislabels "
                        f"(default {OUTLIER_M}; 0 = off)")


def take_name(path):
    return os.path.splitext(os.path.basename(path))[0]


def label_and_solve(path, outdir, options):
    """The Blender-free pipeline for one take; returns its report and the results
    (layout, labels, confidence, tracklet ids, solve or None) for the .blend."""
    import numpy as np

    from ..io.c3d_io import read_c3d, write_c3d
    from ..labelling.labelled_take import assemble, drop_unsure, with_unlabelled
    from ..labelling.networks import label_capture
    from ..body.layouts import load_layout

    name = take_name(path)
    timings = {}
    t = time.perf_counter()
    raw = read_c3d(path)
    timings["read_s"] = time.perf_counter() - t
    layout = load_layout(options["layout"])
    t = time.perf_counter()
    result = label_capture(raw, layout, per_frame=options["per_frame"], tracklet_params=options["params"])
    timings["label_s"] = time.perf_counter() - t
    labels = drop_unsure(result.labels, result.confidence, options["null_threshold"])
    take = assemble(raw, labels, layout.names, result.confidence)
    out_c3d = os.path.join(outdir, f"{name}.labelled.c3d")
    markers = take.markers
    markers.name = name
    write_c3d(with_unlabelled(markers, take.unlabelled), out_c3d)
    present = np.isfinite(markers.positions[..., 0])
    res = None
    report = {
        "take": name, "input": path, "frames": raw.n_frames, "frame_rate": raw.frame_rate,
        "raw_points": raw.n_points, "layout": layout.name,
        "labelled_c3d": out_c3d, "per_frame": options["per_frame"],
        "markers_present_percent": round(100 * float(present.mean()), 3),
        "mean_confidence": round(float(np.nanmean(take.confidence)), 4) if present.any() else None,
        "unlabelled_trajectories": take.unlabelled.n_points,
    }
    if not options["no_solve"]:
        from ..io.bvh_write import write_bvh
        from ..solving.solve import flip_frames, marker_residuals, solve_capture
        t = time.perf_counter()
        res = solve_capture(markers, layout, max_gap=options["max_fill_gap"],
                            repair_flips=options.get("repair_flips", True),
                            anatomical=options.get("finger_hinges", False),
                            outlier_m=options.get("outlier_m", OUTLIER_M))
        timings["solve_s"] = time.perf_counter() - t
        out_bvh = os.path.join(outdir, f"{name}.bvh")
        write_bvh(out_bvh, res.skeleton, res.root_translation, res.local_rot, raw.frame_rate)
        resid = marker_residuals(res, layout)
        report.update({
            "bvh": out_bvh,
            "marker_residual_mm": round(1000 * float(np.nanmean(resid)), 2) if np.isfinite(resid).any() else None,
            "filled_samples": int(res.filled.sum()) if res.filled is not None else 0,
            "flip_frames": flip_frames(res),
            "outlier_samples": int(res.outliers.sum()),
        })
    from ..io.quality_report import take_report, write_report_png
    filled = res.filled if res is not None else None
    shown = present if filled is None else present | filled
    report["quality"] = take_report(layout.names, shown, filled, take.confidence, frame_rate=raw.frame_rate)
    report["quality_png"] = write_report_png(os.path.join(outdir, f"{name}.quality.png"),
                                             shown, filled, take.confidence)
    truth_path = os.path.splitext(path)[0] + ".truth.npz"
    if os.path.isfile(truth_path):  # a synthetic take: score against its ground truth
        report["truth_metrics"] = truth_metrics(truth_path, raw, labels, layout, res)
    report["timings"] = {k: round(v, 3) for k, v in timings.items()}
    return report, (layout, labels, result.confidence, result.tracklet_ids, res)


def truth_metrics(truth_path, raw, labels, layout, solved) -> dict:
    """Labelling F1/accuracy and, when solved, MPJPE/MPJRE against a synthetic take's truth."""
    import numpy as np

    from ..evaluation.label import metrics
    with np.load(truth_path) as data:
        truth = {k: data[k] for k in data.files}
    true = truth["point_marker"].astype(np.int64)
    if true.shape != labels.shape:
        raise RomoError(f"truth has shape {true.shape}, the take {labels.shape}", truth_path)
    vis = raw.visible
    out = {k: (round(v, 3) if isinstance(v, float) else v)
           for k, v in metrics(np.where(true >= 0, true, -1)[vis], labels[vis], layout).items()}
    if solved is not None:
        from ..evaluation.solve import _summary, pose_errors
        errors = pose_errors(solved.local_rot, solved.joint_positions, truth)
        out.update({k: round(v, 3) for k, v in _summary(*errors).items()})
    return out


def build_blend(path, outdir, options, layout, labels, confidence, tracklet_ids, solved) -> dict:
    """The take in Blender from the results already computed (no second labelling):
    the add-on's import operator, then its own label and solve writers."""
    from ..blender_session import addon_module, empty_scene, import_bpy

    bpy = import_bpy()
    label_state = addon_module("operators.label_state")
    solve_op = addon_module("operators.solve")
    take_store = addon_module("operators.take_store")
    # The add-on has its own copy of the core: hand it names and arrays, not our objects.
    layout = addon_module("romo_blender.layouts").load_layout(options["layout"])
    empty_scene()
    if bpy.ops.romo.import_c3d(filepath=os.path.abspath(path)) != {"FINISHED"}:
        raise RomoError("Blender import did not finish", path)
    take = take_store.take_collection(bpy.context)
    raw = take_store.capture_for_collection(take)
    settings = bpy.context.scene.romo  # so Re-label in the .blend uses the same settings
    if layout.name in _builtin_layouts():
        settings.layout = layout.name
    else:
        settings.layout, settings.layout_file = "CUSTOM", os.path.abspath(options["layout"])
    p = options["params"]
    settings.lambda_fet, settings.th_pos, settings.th_fet, settings.q, settings.window = (
        p.lambda_fet, p.th_pos, p.th_fet, p.q, p.window)
    settings.null_threshold, settings.max_fill_gap = options["null_threshold"], options["max_fill_gap"]
    settings.repair_flips = options.get("repair_flips", True)
    settings.finger_hinges = options.get("finger_hinges", False)
    settings.outlier_distance = options.get("outlier_m", OUTLIER_M)
    state = label_state.LabelState(take, layout, raw, labels, confidence, None, tracklet_ids)
    state.rebuild(bpy.context)
    if solved is not None:
        solve_op.write_solve(take, layout, solved)
    blend = os.path.abspath(os.path.join(outdir, f"{take_name(path)}.blend"))
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    return {"blend": blend}


def _builtin_layouts():
    from ..body.layouts import available_layouts
    return available_layouts()


def process_one(path, outdir, options) -> dict:
    try:
        if not os.path.isfile(path):
            raise RomoError("file not found", path)
        if os.path.abspath(os.path.dirname(path)) == os.path.abspath(outdir) and path.endswith(".labelled.c3d"):
            raise RomoError("this is an output of process; pick the original take", path)
        report, results = label_and_solve(path, outdir, options)
        if options["blend"]:
            with stdout_to_stderr():  # Blender's report lines stay off the JSON output
                report.update(build_blend(path, outdir, options, *results))
        with open(os.path.join(outdir, f"{take_name(path)}.report.json"), "w") as fh:
            json.dump(report, fh, indent=2)
        stale = os.path.join(outdir, f"{take_name(path)}.error.txt")
        if os.path.exists(stale):  # from an earlier failed run of this take
            os.remove(stale)
        return report
    except RomoError as exc:
        if exc.path is None:
            exc.path = path
        return {"error": str(exc)}
    except Exception as exc:  # a bug must not stop the batch: one line here, details in a file
        import traceback
        log = os.path.join(outdir, f"{take_name(path)}.error.txt")
        with open(log, "w") as fh:
            fh.write(traceback.format_exc())
        return {"error": f"{path}: internal error ({type(exc).__name__}: {exc}); details in {log}"}


def run(args) -> int:
    try:
        os.makedirs(args.output, exist_ok=True)
    except OSError as exc:
        raise RomoError(f"cannot create output folder ({exc.strerror})", args.output) from None
    if not os.access(args.output, os.W_OK):
        raise RomoError("output folder is not writable", args.output)
    if args.jobs < 1:
        raise RomoError(f"-j must be at least 1, got {args.jobs}")
    if not 0.0 <= args.null_threshold <= 1.0:
        raise RomoError(f"--null-threshold must be in 0..1, got {args.null_threshold}")
    if not args.outlier_distance >= 0:
        raise RomoError(f"--outlier-distance must be >= 0 metres (0 = off), got {args.outlier_distance}")
    from ..labelling.networks import tracklet_defaults
    from ..body.layouts import load_layout
    from ..tracking.tracklets import tracklet_params_from_args
    layout = load_layout(args.layout)  # a bad layout is one error up front, not one per take
    params = tracklet_params_from_args(args, tracklet_defaults(layout))
    options = {"layout": args.layout, "per_frame": args.per_frame, "no_solve": args.no_solve,
               "blend": args.blend, "params": params, "max_fill_gap": args.max_fill_gap,
               "null_threshold": args.null_threshold, "repair_flips": not args.no_flip_repair,
               "finger_hinges": args.finger_hinges,
               "outlier_m": args.outlier_distance}
    inputs = list(dict.fromkeys(args.inputs))
    failed = 0
    done = 0

    def show(path, report):
        nonlocal failed, done
        done += 1
        if "error" in report:
            failed += 1
            print(f"error: {report['error']}", file=sys.stderr)
        else:
            print(json.dumps(report))
        print(f"[{done}/{len(inputs)}] {os.path.basename(path)} {'FAILED' if 'error' in report else 'ok'}",
              file=sys.stderr)

    if args.jobs == 1 or len(inputs) == 1:
        for path in inputs:
            show(path, process_one(path, args.output, options))
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(process_one, p, args.output, options): p for p in inputs}
            for fut in as_completed(futures):
                show(futures[fut], fut.result())
    return 2 if failed else 0
