"""``process IN.c3d... -o OUTDIR``: the whole job on takes, without opening Blender.

Per take: read -> label (networks + tracklets) -> solve -> write
``<take>.labelled.c3d``, ``<take>.bvh``, ``<take>.quality.png``, ``<take>.report.html``
and ``<take>.report.json``; with
``--blend`` also the Blender scene (raw and labelled markers, solved armature)
as ``<take>.blend``. Many takes run in parallel with ``-j N`` (processes here), ``--workers N``
(a local Dask cluster) or ``--scheduler tcp://HOST:PORT`` (a Dask cluster: dask_batch.py); a
take that fails prints one error line and the others still complete (exit status 2 if any
failed). Each take's stages show on stderr as it runs (progress.py).
"""

import contextlib
import dataclasses
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed

from dataclasses import asdict

from ..errors import RomoError, stdout_to_stderr
from ..io.c3d_io import add_up_axis_argument
from ..labelling.labelled_take import DEFAULT_NULL_THRESHOLD
from ..solving.params import MAX_FILL_GAP, add_solve_arguments, solve_params_from_args
from .progress import ProgressLines, TakeProgress

HELP = "label and solve C3D takes: labelled C3D, BVH, a JSON report, optionally a .blend"


def add_arguments(p):
    p.add_argument("inputs", nargs="+", metavar="IN.c3d")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the results")
    p.add_argument("--layout", default="production", help="marker layout name or TOML file (default production)")
    p.add_argument("--per-frame", action="store_true", help="label each frame alone (no tracklets)")
    p.add_argument("--no-solve", action="store_true", help="stop after labelling")
    p.add_argument("--hands", choices=["auto", "on", "off"], default="auto",
                   help="the layout's hand networks: auto (used where the take has finger markers), on, or "
                        "off (a body-only capture: every point labelled by the body network)")
    p.add_argument("--placement", default="auto", metavar="NAME",
                   help="the networks' marker placement: auto (a layout's placement variant, models/variants/, "
                        "labels a take whose points fit it clearly better), shipped, or a variant's name")
    p.add_argument("--rom", action="store_true",
                   help="the takes are range-of-motion takes (to calibrate a subject from): a placement variant's "
                        "ROM networks label them where it has them")
    p.add_argument("--blend", action="store_true", help="also build and save a .blend per take (needs bpy)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("-j", "--jobs", type=int, default=1, help="takes processed in parallel")
    where.add_argument("--workers", type=int, metavar="N",
                       help="start a local Dask cluster of N worker processes and run the takes on it")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="run each take as a task on this Dask cluster (paths: absolute, on storage "
                            "every worker sees)")
    p.add_argument("--alias", metavar="NAMES.toml",
                   help="write the labelled C3D in a studio's marker names: a TOML [aliases] table "
                        "(studio name = \"LAYOUT_NAME\")")
    p.add_argument("--allow-truncated", action="store_true",
                   help="process a file holding fewer frames than its header declares (warns; the report "
                        "records frames_declared and frames_read)")
    add_up_axis_argument(p)
    from ..tracking.tracklets import add_tracklet_arguments
    add_tracklet_arguments(p)
    p.add_argument("--null-threshold", type=float, default=DEFAULT_NULL_THRESHOLD,
                   help="labels less confident than this (0-1) are left unlabelled")
    p.add_argument("--max-fill-gap", type=int, default=MAX_FILL_GAP,
                   help="longest gap filled before solving (frames)")
    add_solve_arguments(p)
    p.add_argument("--subject", metavar="SUBJECT.json",
                   help="solve every take on this calibrated performer (python -m romo_blender calibrate)")


OUTPUTS = (".labelled.c3d", ".bvh", ".quality.png", ".report.html", ".report.json", ".blend")  # <take><suffix>


def take_name(path):
    return os.path.splitext(os.path.basename(path))[0]


def remove_stale_parts(path, outdir) -> None:
    """The temporary files a killed earlier run of this take left (a lost Dask worker's)."""
    from ..io.atomic_files import stale_parts
    for suffix in OUTPUTS:
        for part in stale_parts(os.path.join(outdir, take_name(path) + suffix)):
            with contextlib.suppress(OSError):  # gone already, or not ours to remove: harmless
                os.remove(part)


def write_outputs(path, outdir, options, outputs, progress=None):
    """The take through the pipeline, its files staged as each stage finishes (the labelled
    C3D, then the BVH, the quality image and the HTML report) at ``outputs.path(final)``
    (atomic_files.StagedOutputs: they appear under their names when the take is done);
    returns its report and the TakeResult. ``progress(stage, fraction)``: see pipeline.process_take."""
    from ..io.c3d_io import write_c3d
    from ..io.quality_report import take_quality
    from ..io.report_html import write_report_html
    from ..io.timeline_png import write_timeline_png
    from ..labelling.labelled_take import with_unlabelled
    from ..pipeline import process_take
    from ..labelling.placement_variants import placement_summary, variant_note
    from ..solving.take_summary import labelling_summary, solve_summary, take_warnings

    name = take_name(path)
    out_c3d = os.path.join(outdir, f"{name}.labelled.c3d")

    def labelled(result):
        result.take.markers.name = name
        markers = result.take.markers
        if options.get("names"):  # the studio's names (--alias) in the labelled C3D
            markers = dataclasses.replace(markers, labels=list(options["names"]))
        write_c3d(with_unlabelled(markers, result.take.unlabelled), outputs.path(out_c3d))

    result = process_take(path, options["layout"], options["params"], options["solve"],
                          per_frame=options["per_frame"], null_threshold=options["null_threshold"],
                          solve=not options["no_solve"], on_labelled=labelled,
                          allow_truncated=options.get("allow_truncated", False), progress=progress,
                          up_axis=options.get("up_axis", "auto"),
                          subject=options.get("subject"), hands=options.get("hands", "auto"),
                          placement=options.get("placement", "auto"), rom=options.get("rom", False))
    if progress is not None:
        progress("writing", None)
    raw, layout, take, res = result.raw, result.layout, result.take, result.solved
    report = {
        "take": name, "input": path, "frames": raw.n_frames, "frame_rate": raw.frame_rate,
        "frames_declared": raw.frames_declared if raw.frames_declared is not None else raw.n_frames,
        "frames_read": raw.n_frames,
        "raw_points": raw.n_points, "layout": layout.name,
        "labelled_c3d": out_c3d, "per_frame": options["per_frame"],
        **labelling_summary(take),
        "take_swaps": [vars(s) for s in result.take_swaps],  # the take check's whole-take swaps
        "warnings": take_warnings(path, raw, result.take_swaps, layout, result.hands,
                                  variant_note(result.placement)),
        "placement": placement_summary(result.placement),
    }
    if res is not None:
        from ..io.bvh_write import write_bvh
        out_bvh = os.path.join(outdir, f"{name}.bvh")
        write_bvh(outputs.path(out_bvh), res.skeleton, res.root_translation, res.local_rot, raw.frame_rate)
        report.update({"bvh": out_bvh, **solve_summary(res, layout)})
        if report["solve_note"]:
            report["warnings"].append(f"{path}: {report['solve_note']}")
    if options.get("subject") is not None:
        report["subject"] = options["subject"].path
        report["subject_relabelled"] = result.subject_changed  # samples the subject check relabelled
    filled = res.filled if res is not None else None
    shown = result.present if filled is None else result.present | filled
    quality = take_quality(name, layout, shown, filled, take.confidence, frame_rate=raw.frame_rate,
                           first_frame=raw.first_frame)
    report["quality"] = quality.numbers
    png = os.path.join(outdir, f"{name}.quality.png")
    html = os.path.join(outdir, f"{name}.report.html")
    write_timeline_png(outputs.path(png), quality)
    write_report_html(outputs.path(html), quality, report)
    report["quality_png"], report["report_html"] = png, html
    truth_path = os.path.splitext(path)[0] + ".truth.npz"
    if os.path.isfile(truth_path):  # a synthetic take: score against its ground truth
        report["truth_metrics"] = truth_metrics(truth_path, raw, result.labels, layout, res)
    report["timings"] = {k: round(v, 3) for k, v in result.timings.items()}
    return report, result


def truth_metrics(truth_path, raw, labels, layout, solved) -> dict:
    """Labelling F1/accuracy and, when solved, MPJPE/MPJRE against a synthetic take's truth."""
    import numpy as np

    from ..dev.evaluation.label import metrics
    with np.load(truth_path) as data:
        truth = {k: data[k] for k in data.files}
    true = truth["point_marker"].astype(np.int64)
    if true.shape != labels.shape:
        raise RomoError(f"truth has shape {true.shape}, the take {labels.shape}", truth_path)
    vis = raw.visible
    out = {k: (round(v, 3) if isinstance(v, float) else v)
           for k, v in metrics(np.where(true >= 0, true, -1)[vis], labels[vis], layout).items()}
    if solved is not None:
        from ..dev.evaluation.solve import pose_errors, pose_summary
        errors = pose_errors(solved.local_rot, solved.joint_positions, truth)
        out.update({k: round(v, 3) for k, v in pose_summary(*errors).items()})
    return out


def build_blend(path, outdir, options, result) -> dict:
    """The take in Blender from the results already computed (no second labelling): the
    add-on's own scene builder, handed names and arrays (it has its own copy of the core)."""
    from ..dev.blender_session import addon_module

    blend = os.path.abspath(os.path.join(outdir, f"{take_name(path)}.blend"))
    addon_module("operators.blend_file").build_blend(
        os.path.abspath(path), blend, options["layout"], asdict(options["params"]), asdict(options["solve"]),
        options["null_threshold"], result.labels, result.confidence, result.tracklet_ids, result.solved,
        allow_truncated=options.get("allow_truncated", False), up_axis=options.get("up_axis", "auto"))
    return {"blend": blend}


def process_one(path, outdir, options, progress=None) -> dict:
    """One take's outputs and report, or ``{"error": line}``; ``progress(stage, fraction)``
    follows it through the stages."""
    from ..io.atomic_files import StagedOutputs
    outputs = StagedOutputs([path])  # the take's files appear together when it is done
    try:
        if not os.path.isfile(path):
            raise RomoError("file not found", path)
        if os.path.abspath(os.path.dirname(path)) == os.path.abspath(outdir) and path.endswith(".labelled.c3d"):
            raise RomoError("this is an output of process; pick the original take", path)
        report, result = write_outputs(path, outdir, options, outputs, progress)
        if options["blend"]:
            with stdout_to_stderr():  # Blender's report lines stay off the JSON output
                report.update(build_blend(path, outdir, options, result))
        with open(outputs.path(os.path.join(outdir, f"{take_name(path)}.report.json")), "w") as fh:
            json.dump(report, fh, indent=2)
        outputs.commit()
        stale = os.path.join(outdir, f"{take_name(path)}.error.txt")
        if os.path.exists(stale):  # from an earlier failed run of this take
            os.remove(stale)
        return report
    except RomoError as exc:
        outputs.discard()
        if exc.path is None:
            exc.path = path
        return {"error": str(exc)}
    except OSError as exc:  # disk full, folder gone: the take's staged files are removed
        outputs.discard()
        return {"error": f"{path}: cannot write its outputs ({exc.strerror or exc})"}
    except Exception as exc:  # a bug must not stop the batch: one line here, details in a file
        import traceback
        outputs.discard()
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
    if args.workers is not None and args.workers < 1:
        raise RomoError(f"--workers must be at least 1, got {args.workers}")
    if not 0.0 <= args.null_threshold <= 1.0:
        raise RomoError(f"--null-threshold must be in 0..1, got {args.null_threshold}")
    if not args.outlier_distance >= 0:
        raise RomoError(f"--outlier-distance must be >= 0 metres (0 = off), got {args.outlier_distance}")
    from ..labelling.networks import tracklet_defaults
    from ..body.label_match import read_alias_file, studio_names
    from ..body.layouts import load_layout
    from ..tracking.tracklets import tracklet_params_from_args
    layout = load_layout(args.layout)  # a bad layout is one error up front, not one per take
    from ..io.subject_file import load_subject
    subject = load_subject(args.subject, layout) if args.subject else None  # so is a bad subject file
    params = tracklet_params_from_args(args, tracklet_defaults(layout))
    if args.placement != "auto":  # an unknown variant is one error up front too
        from ..labelling.placement_variants import variant_named
        variant_named(args.placement, layout.name)
    solve = solve_params_from_args(args, max_fill_gap=args.max_fill_gap)
    options = {"layout": args.layout, "per_frame": args.per_frame, "no_solve": args.no_solve,
               "blend": args.blend, "params": params, "solve": solve,
               "null_threshold": args.null_threshold, "allow_truncated": args.allow_truncated,
               "up_axis": args.up_axis,
               "names": studio_names(layout, read_alias_file(args.alias, layout)) if args.alias else None,
               "subject": subject, "hands": {"auto": "auto", "on": True, "off": False}[args.hands],
               "placement": args.placement, "rom": args.rom}
    inputs = list(dict.fromkeys(args.inputs))
    failed = 0
    done = 0
    dask = args.scheduler is not None or args.workers is not None
    lines = ProgressLines(parallel=len(inputs) > 1 and (args.jobs > 1 or dask))

    def show(path, report):
        nonlocal failed, done
        lines.clear()
        done += 1
        if "error" in report:
            failed += 1
            print(f"error: {report['error']}", file=sys.stderr)
        else:
            for line in report.get("warnings", []):
                print(f"warning: {line}", file=sys.stderr)
            print(json.dumps(report))
        print(f"[{done}/{len(inputs)}] {os.path.basename(path)} {'FAILED' if 'error' in report else 'ok'}",
              file=sys.stderr)

    if dask:
        from .dask_batch import run_on_dask
        run_on_dask(inputs, args.output, options, show, lines, args.scheduler, args.workers)
    elif args.jobs == 1 or len(inputs) == 1:
        for path in inputs:
            show(path, process_one(path, args.output, options, lines.take(os.path.basename(path))))
    else:  # each worker process prints its takes' progress itself
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(process_one, p, args.output, options, TakeProgress(os.path.basename(p))): p
                       for p in inputs}
            for fut in as_completed(futures):
                show(futures[fut], fut.result())
    return 2 if failed else 0
