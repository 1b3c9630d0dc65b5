"""``eval sweep``: the tracklet parameters over a grid, on synthetic validation takes.

This is how TrackletParams' defaults are chosen. The validation seeds (default
2000-2007) are not the held-out seeds of ``eval label`` (1000-1019), so the table
there is not tuned on. The networks run once per take; every grid point only
re-runs the tracklet stage on the stored features and scores. The objective is
the mean of body and hand F1 over the noise presets (body F1 alone for a layout
without hands).
"""

import itertools
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from ...errors import RomoError
from ...labelling.networks import tracklet_defaults
from .label import label_cases, load_cases, score, through_tracklets

HELP = ("sweep lambda_fet, th_pos, th_fet, q, window and the rigid check's thresholds on synthetic "
        "validation takes (chooses the defaults)")

GRID = {"lambda_fet": "0,0.1,0.2,0.4", "th_pos": "0.05,0.08,0.12", "th_fet": "0.3,0.5,1.0",
        "q": "0,1", "window": "1,4,8", "rigid_release": "0.01", "rigid_accept": "0.004"}


def add_arguments(p):
    p.add_argument("--layout", default="production", help="layout (default production)")
    p.add_argument("--noise", default="production,grab", help="comma list of noise presets (default production,grab)")
    p.add_argument("--seeds", default="2000-2007", help="validation seeds (default 2000-2007, not eval label's)")
    p.add_argument("--frames", type=int, default=300, help="frames per take (default 300)")
    p.add_argument("--models", default=None, help="model folder (default models/)")
    for name, values in GRID.items():
        p.add_argument("--" + name.replace("_", "-"), default=values, help=f"comma list (default {values})")
    p.add_argument("--acro", type=float, default=0.0, metavar="SHARE",
                   help="share of the validation motion that is acrobatics (default 0)")
    p.add_argument("--write", action="store_true",
                   help="write the best grid point as the layout's defaults (models/<layout>_tracklets.json)")
    p.add_argument("--top", type=int, default=10, help="rows of the table kept in the output (default 10)")


def _values(text, kind, name):
    try:
        out = [kind(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise RomoError(f"--{name.replace('_', '-')}: expected a comma list of numbers, got {text!r}") from None
    if not out:
        raise RomoError(f"--{name.replace('_', '-')}: no values")
    return out


def objective(m: dict) -> float:
    vals = [m[k] for k in ("body_f1", "hand_f1") if m.get(k) is not None]
    return float(np.mean(vals)) if vals else float("nan")


def run(args) -> dict:
    t0 = time.time()
    base = tracklet_defaults(args.layout, args.models)
    axes = {name: _values(getattr(args, name), type(getattr(base, name)), name) for name in GRID}
    grid = [replace(base, **dict(zip(axes, combo))) for combo in itertools.product(*axes.values())]
    for p in grid:
        p.check()
    sets = []  # per noise preset: (cases, per-frame results)
    for noise in [n.strip() for n in args.noise.split(",") if n.strip()]:
        src = SimpleNamespace(synth=True, layout=args.layout, seeds=args.seeds, frames=args.frames, noise=noise,
                              acro=args.acro)
        layout, cases, _ = load_cases(src)
        results, _ = label_cases(cases, layout, model_dir=args.models)
        sets.append((noise, cases, results))
    per_frame = {noise: score(cases, [r.labels for r in res], layout) for noise, cases, res in sets}
    rows = []
    for p in grid:
        by_noise = {noise: score(cases, [through_tracklets(c, r, p, layout) for c, r in zip(cases, res)], layout)
                    for noise, cases, res in sets}
        row = {name: getattr(p, name) for name in GRID}
        row["objective"] = float(np.mean([objective(m) for m in by_noise.values()]))
        for noise, m in by_noise.items():
            row[f"{noise}_body_f1"], row[f"{noise}_hand_f1"] = m["body_f1"], m["hand_f1"]
        rows.append(row)
    rows.sort(key=lambda r: -r["objective"])
    defaults = next((r for r in rows if all(r[n] == getattr(base, n) for n in GRID)), None)
    out = {"layout": layout.name, "noise": args.noise, "seeds": args.seeds, "frames_per_take": args.frames,
           "acro": args.acro, "grid_points": len(grid), "best": rows[0], "current_defaults": defaults,
           "per_frame": per_frame, "top": rows[:max(1, args.top)], "seconds": round(time.time() - t0, 1)}
    if args.write:
        out["written"] = write_defaults(layout.name, args, rows[0], defaults)
    return out


def write_defaults(layout_name, args, best, defaults):
    """The best grid point as the layout's tracklet defaults (models/<layout>_tracklets.json)."""
    import datetime
    import json

    from ...labelling.networks import model_paths
    path = model_paths(layout_name, "tracklets", args.models)[1]
    flags = [f"--layout {layout_name} --noise {args.noise} --seeds {args.seeds} --frames {args.frames}"]
    flags += [f"--acro {args.acro}"] if args.acro else []
    flags += [f"--{name.replace('_', '-')} {getattr(args, name)}" for name in GRID]
    card = {"layout": layout_name, "params": {name: best[name] for name in GRID},
            "chosen_by": {"command": "python -m romo_blender eval sweep " + " ".join(flags),
                          "objective": best["objective"],
                          "objective_of_previous_defaults": defaults["objective"] if defaults else None},
            "note": "thresholds for the features of the models beside this file; sweep again after retraining",
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    try:
        with open(path, "w") as f:
            json.dump(card, f, indent=1)
    except OSError as exc:
        raise RomoError(f"cannot write the tracklet defaults ({exc.strerror})", path) from None
    return path
