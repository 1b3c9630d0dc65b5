"""``solve labelled.c3d --layout L -o take.bvh``: gap fill, solver networks, hybrid IK, BVH."""

import os
import sys

import numpy as np

from ..errors import RomoError
from ..io.c3d_io import add_up_axis_argument
from ..solving.params import add_solve_arguments, solve_params_from_args

HELP = "solve a labelled C3D into the template skeleton and write a BVH (and optionally an .npz)"


def add_arguments(p):
    p.add_argument("input", metavar="LABELLED.c3d", help="labelled C3D (marker names of the layout)")
    p.add_argument("-o", "--output", required=True, metavar="TAKE.bvh", help="BVH file to write")
    p.add_argument("--layout", default="production", help="marker layout name or .toml (default production)")
    # this command's flag and default predate SolveParams (max_fill_gap, 60): kept for its users
    p.add_argument("--max-gap", type=int, default=200, help="longest gap (frames) to fill (default 200)")
    p.add_argument("--allow-truncated", action="store_true",
                   help="solve a file holding fewer frames than its header declares (warns)")
    add_up_axis_argument(p)
    p.add_argument("--no-fill", action="store_true", help="do not fill gaps (the networks see them as missing)")
    p.add_argument("--no-fk-correction", action="store_true",
                   help="swing from J_child - J_joint instead of the FK-corrected J_child - J'_joint (ablation)")
    add_solve_arguments(p)
    p.add_argument("--subject", metavar="SUBJECT.json",
                   help="a calibrated performer (python -m romo_blender calibrate): its bone lengths and marker "
                        "offsets, the poses fitted to them")
    p.add_argument("--units", default="cm", choices=["m", "cm", "mm"], help="BVH units (default cm)")
    p.add_argument("--z-up", action="store_true", help="keep Blender's Z-up axes in the BVH (default Y up)")
    p.add_argument("--npz", metavar="FILE.npz", help="also save the solve (root, quaternions w,x,y,z, offsets, "
                   "joint positions, names, parents)")
    p.add_argument("--models", default=None, help="model folder (default: the repository's models/)")
    p.add_argument("--alias", metavar="NAMES.toml",
                   help="the file's marker names as a TOML [aliases] table (file name = \"LAYOUT_NAME\"), "
                        "beside the layout's own [aliases]")


def save_npz(path, res):
    np.savez_compressed(
        path, root_translation=res.root_translation.astype(np.float32),
        rotations_wxyz=res.rotations.astype(np.float32), offsets=res.offsets,
        joint_positions=res.joint_positions.astype(np.float32), joint_names=np.array(res.skeleton.names),
        parents=np.asarray(res.skeleton.parents), end_names=np.array(res.skeleton.end_names),
        end_parents=res.skeleton.end_parents, end_offsets=res.skeleton.end_offsets,
        frame_rate=np.array(res.frame_rate), filled=res.filled)


def run(args) -> int:
    from ..io.bvh_write import write_result_bvh
    from ..io.c3d_io import read_c3d
    from ..body.label_match import marker_name, mismatch_message, read_alias_file
    from ..body.layouts import load_layout
    from ..io.subject_file import load_subject
    from ..solving.solve import flip_frames, hands_note, marker_residuals, solve_capture

    out = os.fspath(args.output)
    if not out.lower().endswith(".bvh"):
        raise RomoError("output must end in .bvh", out)
    layout = load_layout(args.layout)
    subject = load_subject(args.subject, layout) if args.subject else None
    cap = read_c3d(args.input, allow_truncated=args.allow_truncated, up_axis=args.up_axis)
    if cap.truncated:
        print(f"warning: {args.input}: {cap.truncation_note()}", file=sys.stderr)
    extra = read_alias_file(args.alias, layout) if args.alias else None
    differs = mismatch_message(cap.labels, layout, extra)
    if differs:
        print(f"warning: {args.input}: {differs}", file=sys.stderr)
    cap.labels = [marker_name(l, layout, extra) or l for l in cap.labels]
    params = solve_params_from_args(args, max_fill_gap=args.max_gap, fill=not args.no_fill,
                                    fk_correction=not args.no_fk_correction)
    res = solve_capture(cap, layout, params, model_dir=args.models, subject=subject)
    write_result_bvh(out, res, units=args.units, y_up=not args.z_up)
    if args.npz:
        save_npz(args.npz, res)
    resid = marker_residuals(res, layout)
    m = res.metrics
    print(f"solved {res.n_frames} frames at {res.frame_rate:g} Hz in {m['total_s']:.2f} s "
          f"({m['frames_per_s']:.0f} frames/s); filled {int(res.filled.sum())} samples, "
          f"{m.get('fill_unfilled_samples', 0)} left as gaps, {m['outlier_samples']} left out as mislabels "
          f"(further than {100 * args.outlier_distance:g} cm from the solve)")
    print(f"marker residual {100 * np.nanmean(resid):.2f} cm mean, {100 * np.nanpercentile(resid, 95):.2f} cm p95; "
          f"{flip_frames(res)} flip frames; subject height {res.skeleton.height:.2f} m"
          + (f" (subject {subject.name or args.subject})" if subject else ""))
    if hands_note(res):
        print(f"note: {args.input}: {hands_note(res)}")
    print(f"wrote {out}" + (f" and {args.npz}" if args.npz else ""))
    return 0
