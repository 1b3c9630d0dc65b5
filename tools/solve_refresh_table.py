"""How the refinement's chord steps were chosen: body / hand errors and flip frames of the
default solve per ``refresh`` (body, fingers) on validation takes (production noise, true
labels), the acrobatic ones' flips included.

    python tools/solve_refresh_table.py [--seed 810000] [--takes 10] [--acro 6] [--refresh 1,1 3,2 4,4]

Prints one JSON line per setting (README "Measured", the solving rows of issue 21)."""

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from romo_blender.body.layouts import load_layout  # noqa: E402
from romo_blender.dev.evaluation.solve import filled_truth_markers, pose_errors, pose_summary  # noqa: E402
from romo_blender.solving.solve import SolverModel, flip_frames, solve_markers  # noqa: E402
from romo_blender.synth.motion import acro_weights  # noqa: E402
from romo_blender.synth.takes import generate_take  # noqa: E402


def refresh_pair(text):
    """'3,2' -> (3, 2): the body's and the fingers' refresh, whole numbers >= 1."""
    try:
        pair = tuple(int(v) for v in text.split(","))
    except ValueError:
        pair = ()
    if len(pair) != 2 or min(pair) < 1:
        raise argparse.ArgumentTypeError(f"expected BODY,FINGERS as two whole numbers >= 1, got {text!r}")
    return pair


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=810000, help="first validation seed (acrobatic takes: +500)")
    p.add_argument("--takes", type=int, default=10)
    p.add_argument("--acro", type=int, default=6, help="takes with half acrobatics")
    p.add_argument("--frames", type=int, default=480)
    p.add_argument("--refresh", nargs="+", type=refresh_pair, default=[(1, 1), (3, 2), (4, 4)], metavar="BODY,FINGERS")
    a = p.parse_args()
    layout = load_layout("production")
    model = SolverModel(layout)
    takes = [generate_take(layout, a.frames, seed=a.seed + k, noise="production") for k in range(a.takes)]
    takes += [generate_take(layout, a.frames, seed=a.seed + 500 + k, noise="production", weights=acro_weights(0.5))
              for k in range(a.acro)]
    inputs = [filled_truth_markers(t, layout) for t in takes]
    for refresh in a.refresh:
        errors, flips, t0 = ([], [], []), [], time.perf_counter()
        for k, (take, (_, meas, Xf, vis)) in enumerate(zip(takes, inputs)):
            r = solve_markers(Xf, vis, layout, model, frame_rate=take.capture.frame_rate, measured=meas, refresh=refresh)
            if k < a.takes:
                for acc, e in zip(errors, pose_errors(r.local_rot, r.joint_positions, take.truth)):
                    acc.append(e)
            flips.append(flip_frames(r))
        summary = pose_summary(*(np.concatenate(e) for e in errors))
        print(json.dumps({"refresh": refresh, **{k: round(v, 4) for k, v in summary.items()},
                          "flip_frames": flips, "flip_frames_total": int(sum(flips)),
                          "seconds": round(time.perf_counter() - t0, 1)}), flush=True)


if __name__ == "__main__":
    main()
