"""``calibrate ROM.labelled.c3d --layout L -o SUBJECT.json``: measure a performer once from a
labelled range-of-motion take (solving.calibration); ``solve`` and ``process`` take the
subject file with ``--subject``."""

import os
import sys

HELP = "measure a performer from a labelled range-of-motion take: a subject file for solve/process --subject"


def add_arguments(p):
    p.add_argument("input", metavar="ROM.c3d", help="labelled ROM take (marker names of the layout; e.g. process --rom "
                   "--no-solve's .labelled.c3d)")
    p.add_argument("-o", "--output", required=True, metavar="SUBJECT.json", help="subject file to write")
    p.add_argument("--layout", default="production", help="marker layout name or .toml (default production)")
    p.add_argument("--name", default=None, help="the performer's name (default: the file's name)")
    p.add_argument("--allow-truncated", action="store_true",
                   help="calibrate from a file holding fewer frames than its header declares (warns)")
    p.add_argument("--models", default=None, help="model folder (default: the repository's models/)")


def run(args) -> int:
    from ..body.layouts import load_layout
    from ..errors import RomoError
    from ..io.c3d_io import read_c3d
    from ..io.subject_file import save_subject
    from ..solving.calibration import calibrate

    out = os.fspath(args.output)
    if not out.lower().endswith(".json"):
        raise RomoError("a subject file must end in .json", out)
    if os.path.abspath(out) == os.path.abspath(args.input):
        raise RomoError("the subject file would overwrite the ROM take", out)
    layout = load_layout(args.layout)
    cap = read_c3d(args.input, allow_truncated=args.allow_truncated)
    if cap.truncated:
        print(f"warning: {args.input}: {cap.truncation_note()}", file=sys.stderr)
    name = args.name if args.name is not None else os.path.splitext(os.path.basename(args.input))[0]
    sub = calibrate(cap, layout, name=name, model_dir=args.models, source=os.path.basename(args.input))
    save_subject(out, sub)
    for line in sub.warnings:
        print(f"warning: {args.input}: {line}", file=sys.stderr)
    src = sub.source
    print(f"calibrated {name!r} from {src['frames']} frames ({src['frames_fitted']} fitted) in {src['seconds']:.1f} s: "
          f"height {sub.skeleton.height:.2f} m, marker residual {sub.residual_mm['mean']:.2f} mm mean, "
          f"{sub.residual_mm['p95']:.2f} mm p95; functional joint centres: {', '.join(src['functional_bones']) or 'none'}")
    print(f"wrote {out}")
    return 0
