"""Print the README's labelling table (markdown) from the project's own evaluation.

    python tools/label_table.py [--seeds 1000-1019] [--frames 300] [--only synth|real] [--json OUT.json]

Each source is one ``eval label --compare`` run (rows: per frame, per frame with the
rigid check, tracklets on positions only, tracklets without and with the rigid check),
plus the single-network baseline per frame where its model exists. Real takes come from ../shared/data/c3d/real and are skipped when absent.
"""

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from romo_blender.dev.evaluation import label as ev  # noqa: E402
from romo_blender.labelling.networks import SINGLE, model_paths  # noqa: E402

REAL = os.path.join(os.path.dirname(ROOT), "shared", "data", "c3d", "real")
ROWS = (("per_frame", "per frame"), ("per_frame_rigid", "per frame + rigid check (no tracklets)"),
        ("positions_only", "tracklets, positions only (lambda_fet 0)"),
        ("tracklets_no_rigid", "tracklets without the rigid check"),
        ("tracklets", "tracklets + rigid check (default)"),
        ("tracklets_take_check", "tracklets + rigid check + take check (option)"))


def run(argv):
    parser = argparse.ArgumentParser()
    ev.add_arguments(parser)
    return ev.run(parser.parse_args(argv))


def fmt(v):
    return "-" if v is None else f"{v:.2f}"


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1000-1019")
    p.add_argument("--frames", default="300")
    p.add_argument("--json", default=None, help="also write every result to this file")
    p.add_argument("--only", choices=("synth", "real"), default=None,
                   help="only the synthetic (production layout) or only the real (cmu41) rows")
    a = p.parse_args()
    synth = ["--synth", "--seeds", a.seeds, "--frames", a.frames]
    sources = [] if a.only == "real" else [("synthetic production", synth + ["--noise", "production"]),
                                           ("synthetic grab", synth + ["--noise", "grab"])]
    real = (("cmu_85_02.c3d", "real CMU 85_02 (cmu41)"), ("hdm05_mm_01-02_03_120.c3d", "real HDM05 (cmu41)"))
    for name, label in () if a.only == "synth" else real:
        if os.path.isfile(os.path.join(REAL, name)):
            sources.append((label, ["--c3d", os.path.join(REAL, name), "--layout", "cmu41"]))
    results = {}
    print("| data | labels | body F1 | body acc | hand F1 | hand acc | null acc |")
    print("|---|---|---|---|---|---|---|")
    for label, argv in sources:
        out = results[label] = run(argv + ["--compare"])
        if out["layout"] == "production" and all(os.path.isfile(f) for f in model_paths("production", SINGLE)):
            base = results[label + " baseline"] = run(argv + ["--per-frame", "--pipeline", SINGLE])
            out["rows"]["single_network"] = {k: base[k] for k in ("body_f1", "body_acc", "hand_f1", "hand_acc",
                                                                   "null_acc")}
        for key, text in ROWS + (("single_network", "single network, per frame (SOMA-style baseline)"),):
            r = out["rows"].get(key)
            if r is not None:
                print(f"| {label} | {text} | {fmt(r['body_f1'])} | {fmt(r['body_acc'])} | {fmt(r['hand_f1'])} "
                      f"| {fmt(r['hand_acc'])} | {fmt(r['null_acc'])} |", flush=True)
        for key, text in ROWS:  # a file exporting markers twice: each copy and its marker scored as one point
            r = out["rows"].get(key, {}).get("coincident_as_one")
            if r is not None:
                print(f"| {label} | {text}, its {out['coincident_points']} duplicate points as one | "
                      f"{fmt(r['body_f1'])} | {fmt(r['body_acc'])} | {fmt(r['hand_f1'])} | {fmt(r['hand_acc'])} "
                      f"| {fmt(r['null_acc'])} |", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
