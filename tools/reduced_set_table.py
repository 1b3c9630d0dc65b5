"""Reduced marker sets: body / hand F1 with and without the absent-label check and the rigid
check's rare-label rule, on synthetic takes with N random body markers absent for the whole take.

    python tools/reduced_set_table.py --layout pig --seeds 9000-9019 [--drops 0,4,8] [--json OUT.json]

One network pass per drop count; the rows differ only after the tracklets. ``rare off`` sets
``rigid_check.RARE_SHARE`` and ``rare_labels.MINOR_SHARE`` to 0 (the rigid check and tracklets
before the rare-label rules), which no CLI flag does.
"""

import argparse
import json
import os
import sys
from dataclasses import replace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from romo_blender.dev.evaluation import label as ev  # noqa: E402
from romo_blender.labelling.networks import through_tracklets, tracklet_defaults  # noqa: E402
from romo_blender.tracking import rare_labels, rigid_check  # noqa: E402

VARIANTS = (("rare off, absent check off", False, False), ("rare on, absent check off", True, False),
            ("rare on, absent check on (default)", True, True))


def run(argv):
    p = argparse.ArgumentParser()
    p.add_argument("--layout", required=True)
    p.add_argument("--seeds", default="9000-9019")
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--drops", default="0,4,8")
    p.add_argument("--models", default=None)
    p.add_argument("--json", default=None, help="also write the rows here")
    args = p.parse_args(argv)
    parser = argparse.ArgumentParser()
    ev.add_arguments(parser)
    rows, rare, minor = [], rigid_check.RARE_SHARE, rare_labels.MINOR_SHARE
    try:
        for drop in args.drops.split(","):
            eval_args = ["--synth", "--layout", args.layout, "--seeds", args.seeds, "--frames", str(args.frames)]
            layout, cases, _ = ev.load_cases(parser.parse_args(eval_args + (["--drop-markers", drop] if drop != "0" else [])))
            results, _ = ev.label_cases(cases, layout, model_dir=args.models)
            base = tracklet_defaults(layout, args.models)
            for name, on, absent in VARIANTS:
                rigid_check.RARE_SHARE, rare_labels.MINOR_SHARE = (rare, minor) if on else (0.0, 0.0)
                rel = [through_tracklets(c.capture, r, replace(base, absent_check=absent), layout=layout)
                       for c, r in zip(cases, results)]
                s = ev.score(cases, [r.labels for r in rel], layout)
                rows.append({"drop": int(drop), "variant": name, "body_f1": round(s["body_f1"], 3),
                             "hand_f1": None if s.get("hand_f1") is None else round(s["hand_f1"], 3),
                             "moves": [f"{ev._name(c, i)}: {m.message()}" for i, (c, r) in enumerate(zip(cases, rel))
                                       for m in r.take_swaps]})
    finally:
        rigid_check.RARE_SHARE, rare_labels.MINOR_SHARE = rare, minor
    print(f"| {args.layout} seeds {args.seeds}, absent markers | variant | body F1 | hand F1 | moves |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['drop']} | {r['variant']} | {r['body_f1']} | {r['hand_f1'] if r['hand_f1'] is not None else '-'} "
              f"| {len(r['moves'])} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"layout": args.layout, "seeds": args.seeds, "frames": args.frames, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    run(sys.argv[1:])
