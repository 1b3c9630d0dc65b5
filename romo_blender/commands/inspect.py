"""``inspect FILE...``: what a C3D holds, one block per file."""

import sys

from ..io.c3d_io import read_c3d
from ..io.capture import duplicate_columns, is_unlabelled
from ..errors import RomoError

HELP = "summarise C3D files: frames, rate, points, units, missing %%, labels"


def add_arguments(p):
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--all-labels", action="store_true", help="list every label, not a summary")
    p.add_argument("--allow-truncated", action="store_true",
                   help="read a file holding fewer frames than its header declares (warns)")


def summary(capture, all_labels=False) -> str:
    labelled = [l for l in capture.labels if not is_unlabelled(l)]
    subjects = sorted({s for s in capture.subjects if s})
    shown = labelled if all_labels or len(labelled) <= 12 else labelled[:12] + ["..."]
    lines = [
        f"  frames   {capture.n_frames} ({capture.duration_s:.2f} s, first frame {capture.first_frame})"
        + (f", header declares {capture.frames_declared}" if capture.truncated else ""),
        f"  rate     {capture.frame_rate:g} Hz",
        f"  points   {capture.n_points} ({len(labelled)} labelled, {capture.n_points - len(labelled)} unlabelled)",
        f"  units    {capture.source_units} (read into metres), screen axes X={capture.source_axes[0]} Y={capture.source_axes[1]}",
        f"  missing  {100 * capture.missing_fraction():.2f}% of samples",
        f"  subjects {', '.join(subjects) if subjects else '-'}",
        f"  labels   {' '.join(shown) if shown else '-'}",
    ]
    dups = duplicate_columns(capture)
    if dups:  # a marker exported twice: a labeller can give its label to only one of them
        names = capture.full_labels()
        lines.append("  doubles  " + ", ".join(f"{names[c]} = {names[k]} ({100 * s:.0f}%)" for c, k, s in dups))
    return "\n".join(lines)


def run(args) -> int:
    failed = 0
    for path in args.files:
        try:
            cap = read_c3d(path, allow_truncated=args.allow_truncated)
        except RomoError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        print(path)
        print(summary(cap, args.all_labels))
        if cap.truncated:
            print(f"warning: {path}: {cap.truncation_note()}", file=sys.stderr)
    return 2 if failed else 0
