"""``train solve --layout NAME``: the solver networks (registered by commands/train.py)."""

from ..errors import RomoError


def add_parser(sub):
    t = sub.add_parser("solve", help="solver networks (joints, twist, bone offsets) for hybrid IK")
    t.add_argument("--layout", default="production", help="layout name or .toml (default production)")
    t.add_argument("--minutes", type=float, default=20.0, help="training budget in minutes, all parts "
                   "together (default 20)")
    t.add_argument("--parts", default="all", help="comma list of body,left_hand,right_hand (default: all "
                   "the layout has)")
    t.add_argument("--batch", type=int, default=256, help="frames per step (default 256)")
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    t.add_argument("--out", default=None, help="model folder (default: the repository's models/)")
    t.add_argument("--eval-every", type=float, default=60.0, help="seconds between validation lines")
    t.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder (default checkpoints/)")
    t.add_argument("--body-frame", default=None, choices=["yaw", "rigid"],
                   help="body normalisation: heading only (yaw) or the pelvis markers' full frame (rigid: "
                        "lying, flips); default yaw, or the --from solver's")
    t.add_argument("--acro", type=float, default=0.0, metavar="SHARE",
                   help="share of the motion segments that are acrobatics (inverted poses; default 0)")
    t.add_argument("--from", dest="init_from", metavar="LAYOUT",
                   help="start from that layout's shipped solver (a new marker set from cmu41): shared markers "
                        "keep their input weights, new ones start at zero; --body-frame follows its card")
    t.add_argument("--resume", action="store_true", help="continue from the checkpoint (e.g. with a lower --lr)")
    return t


def _body_frame_of(source):
    """The body frame of layout ``source``'s shipped solver (its card), or None."""
    from ..solving.solve import model_path
    from .cards import read_card
    return read_card(model_path(source)[1]).get("body_frame")


def run(args) -> int:
    from . import import_torch
    import_torch(args.threads)
    from ..body.layouts import load_layout
    from ..solving.solve import part_specs
    from ..synth.motion import acro_weights
    from .solve_train import train_solver

    layout = load_layout(args.layout)
    body_frame = args.body_frame or (_body_frame_of(args.init_from) if args.init_from else None) or "yaw"
    acro_weights(args.acro)  # a bad share is refused before training starts
    have = list(part_specs(layout, body_frame))
    parts = have if args.parts == "all" else [p.strip() for p in args.parts.split(",")]
    bad = [p for p in parts if p not in have]
    if bad:
        raise RomoError(f"layout {layout.name!r} has no part {bad[0]!r} (it has {', '.join(have)})")
    train_solver(layout, args.minutes, args.batch, args.lr, args.seed, args.out,
                 eval_every=args.eval_every, parts=parts, ckpt_dir=args.checkpoints, resume=args.resume,
                 body_frame=body_frame, acro=args.acro, init_from=args.init_from)
    return 0


if __name__ == "__main__":  # python -m romo_blender.training.solve_cli (without train.py)
    import argparse
    import sys
    ap = argparse.ArgumentParser(prog="python -m romo_blender.training.solve_cli")
    add_parser(ap.add_subparsers(dest="what", required=True))
    sys.exit(run(ap.parse_args()))
