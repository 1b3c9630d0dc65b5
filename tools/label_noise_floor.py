"""How far the labelling table's rows move when nothing that matters changes.

Two perturbations of the same generated takes (`eval label --synth`'s seeds and frames):
- ``--shift-mm``: every take moved by that much (the networks centre each frame, the
  tracklets and the rigid check read distances): only float rounding changes;
- ``--yaw-sd``: every frame's alignment turned by a random yaw of that standard deviation
  (degrees; the networks were trained with 5-20 deg of heading noise), one draw per
  ``--draws`` seed: what any change of the headings, or of the networks' outputs, does.

A lever that changes the networks' outputs moves the rows by about as much as the yaw draws
do, so its accuracy rule needs a margin above this spread, or more takes.

    python tools/label_noise_floor.py --noise production --yaw-sd 1 --draws 4
"""

import argparse
import json
import os
import sys
from dataclasses import replace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from romo_blender.body.layouts import load_layout  # noqa: E402
from romo_blender.body.rotations import yaw_matrix  # noqa: E402
from romo_blender.dev.benchmarks.swapped import swapped  # noqa: E402
from romo_blender.dev.evaluation.label import Case, parse_seeds, score, through_tracklets  # noqa: E402
from romo_blender.labelling import networks  # noqa: E402
from romo_blender.onnx_sessions import DEFAULT, using  # noqa: E402
from romo_blender.synth.takes import generate_take  # noqa: E402


def turned(sd_deg: float, seed: int):
    """The alignment with each frame's rotation turned by a yaw ~ N(0, sd_deg)."""
    rng = np.random.default_rng(seed)
    aligned = networks._aligned

    def jittered(net, pts, mask):
        R = aligned(net, pts, mask)
        return (R @ yaw_matrix(np.radians(rng.normal(0.0, sd_deg, len(R))))).astype(np.float32)
    return swapped(networks, "_aligned", jittered)


def rows(cases, layout, params) -> dict:
    # one chunk at a time: the yaw draws follow the frames' order
    with using(replace(DEFAULT, chunks=1)):
        res = [networks.label_capture(c.capture, layout, per_frame=True) for c in cases]
    pf = score(cases, [r.labels for r in res], layout)
    tr = score(cases, [through_tracklets(c, r, params, layout) for c, r in zip(cases, res)], layout)
    return {"per_frame": [round(pf["body_f1"], 3), round(pf.get("hand_f1") or 0, 3)],
            "tracklets": [round(tr["body_f1"], 3), round(tr.get("hand_f1") or 0, 3)]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--layout", default="production")
    p.add_argument("--noise", default="production")
    p.add_argument("--seeds", default="2000-2019", help="generated takes (default the validation seeds)")
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--shift-mm", type=float, nargs="*", default=[], help="takes moved by these amounts")
    p.add_argument("--yaw-sd", type=float, default=0.0, help="heading turns' sd in degrees (0: none)")
    p.add_argument("--draws", type=int, default=4, help="yaw draws (seeds 1..draws)")
    args = p.parse_args(argv)
    layout = load_layout(args.layout)
    params = networks.tracklet_defaults(layout)
    takes = [generate_take(layout, n_frames=args.frames, seed=s, noise=args.noise) for s in parse_seeds(args.seeds)]
    cases = [Case(t.capture, t.truth["point_marker"].astype(np.int64)) for t in takes]
    out = {"layout": layout.name, "noise": args.noise, "seeds": args.seeds, "frames": args.frames,
           "as_is": rows(cases, layout, params)}
    for mm in args.shift_mm:
        moved = [Case(replace(c.capture, positions=c.capture.positions + np.float32(mm / 1000) *
                              np.array([1.0, 0.5, 0.0], np.float32)), c.truth) for c in cases]
        out[f"moved_{mm:g}mm"] = rows(moved, layout, params)
    for d in range(1, args.draws + 1) if args.yaw_sd > 0 else ():
        with turned(args.yaw_sd, d):
            out[f"yaw_{args.yaw_sd:g}deg_draw{d}"] = rows(cases, layout, params)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
