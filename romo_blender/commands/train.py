"""``train label --layout NAME``: train the labelling networks on synthetic frames and
export them to ONNX with model cards (needs torch: requirements-train.txt)."""

import os

from ..errors import RomoError

HELP = "train networks (label, solve) on synthetic data with torch on the CPU; export ONNX to models/"
STAGES = ("align", "seg", "body", "hand")
ABSENT = "0.25,10"  # train layout's default: new layouts' labellers learn takes without some markers


def add_arguments(p):
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    t = sub.add_parser("label", help="alignment, segmentation and part labelling networks")
    t.add_argument("--layout", default="production", help="layout name or .toml (default production)")
    t.add_argument("--stages", default="all",
                   help="comma list of align,seg,body,hand (default: all the layout needs), or single "
                        "(the one-network baseline, for eval label --pipeline single)")
    t.add_argument("--minutes", type=float, default=10.0, help="training budget per stage in minutes (default 10)")
    t.add_argument("--batch", type=int, default=64, help="frames per step (default 64)")
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    t.add_argument("--out", default=None, help="model folder (default: the repository's models/)")
    t.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder (resumed from; default checkpoints/)")
    t.add_argument("--fresh", action="store_true", help="ignore existing checkpoints")
    t.add_argument("--from", "--init-from", dest="init_from", metavar="LAYOUT|DIR",
                   help="start each stage from that layout's shipped ONNX model (or a model folder's) "
                        "instead of random weights: fine-tuning without checkpoints (a resumed checkpoint wins). "
                        "Another layout (a new marker set from cmu41) is mapped marker by marker: shared "
                        "markers keep their heads, new ones get new heads; --align follows its models")
    t.add_argument("--eval-every", type=float, default=60.0, help="seconds between validation lines")
    t.add_argument("--align", choices=("heading", "root"), default=None,
                   help="canonical frame: heading (about +Z) or the root's full rotation (default heading, "
                        "or what the --from models use)")
    t.add_argument("--tilt-prob", type=float, default=0.0,
                   help="share of frames turned about a horizontal axis (flips, lying; default 0)")
    t.add_argument("--acro", type=float, default=0.0, metavar="SHARE",
                   help="share of the motion segments that are acrobatics (somersaults, handsprings, "
                        "cartwheels, handstands: inverted poses; default 0)")
    t.add_argument("--hard-poses", type=float, default=0.0, metavar="SHARE",
                   help="share of the motion segments that are high kicks, crossed-leg turns, lying and "
                        "static calibration poses (default 0)")
    t.add_argument("--rom-share", type=float, default=0.0, metavar="SHARE",
                   help="share of the training poses from calibration ROMs (T-pose, each joint through its "
                        "range, the fingers' tendon glides; synth --rom's motion; default 0)")
    t.add_argument("--val-rom-share", type=float, default=0.0, metavar="SHARE",
                   help="share of the validation poses from calibration ROMs, which choose the checkpoint (default "
                        "0: procedural poses; e.g. 0.8 for a network that labels only ROMs, a variant's rom/ folder)")
    t.add_argument("--placement-share", type=float, default=None, metavar="SHARE",
                   help="share of the training and validation subjects placed as another lab places the set (the "
                        "layout's [placement] table; default: its probability, 0.5 for production); e.g. 1 for a "
                        "placement variant's networks, which label only the takes placed so")
    t.add_argument("--yaw-noise", default="5,20,0.3", metavar="SD,SD_WIDE,SHARE",
                   help="heading error (deg) the later stages train with: sd, a wider sd and the share of frames "
                        "with it (default 5,20,0.3; match it to the alignment model's error)")
    t.add_argument("--hand-context", type=float, default=None, metavar="M",
                   help="hand stage: body points within M metres of a hand join its cloud as context "
                        "(default 0.15; 0 = the hand points alone)")
    t.add_argument("--hand-wrist-labels", action="store_true",
                   help="hand stage: also label the hand's own body markers (those riding its wrist, IHAND / "
                        "OHAND), which the segmentation puts in the hand's cloud as often as in the body's")
    t.add_argument("--body-context", default="0.08,0.3", metavar="M,SHARE",
                   help="body stage: hand points within M metres of a body point join its cloud as points to leave "
                        "unlabelled, each with probability SHARE (default 0.08,0.3; 0,0 = off)")
    t.add_argument("--no-local", action="store_true",
                   help="ablation: attention layers only, no local aggregation (use with --out and --checkpoints "
                        "folders of its own)")
    t.add_argument("--size", default=None, metavar="WIDTH,LAYERS",
                   help="network width (feature channels, a multiple of 4) and layers of the stages trained "
                        "(default: each stage's own, training.label.CONFIGS); a smaller network labels faster "
                        "(use with --out and --checkpoints folders of its own)")
    t.add_argument("--absent", default="0,0", metavar="SHARE,MOST",
                   help="share of the training frames that lack 1 to MOST body markers altogether (reduced "
                        "marker sets, a marker that fell off; default 0,0 = off)")
    t.add_argument("--real", nargs="+", default=[], metavar="LABELLED.c3d",
                   help="real labelled takes (files or folders) whose frames join the training batches "
                        "(validation stays synthetic)")
    t.add_argument("--real-share", type=float, default=0.3, metavar="SHARE",
                   help="share of the batches made of --real frames (default 0.3)")
    t.add_argument("--real-alias", metavar="FILE",
                   help="TOML [aliases] table mapping the --real files' label names to the layout's "
                        "(as eval label --alias)")
    t.add_argument("--real-up-axis", choices=("auto", "Z", "Y"), default="auto",
                   help="the --real files' up axis (as eval label --up-axis)")
    t.add_argument("--real-swapped", action="append", default=[], metavar="A,B",
                   help="the --real files name markers A and B the other way round from anatomy: train on "
                        "them exchanged (repeatable; as eval label --file-swapped)")
    t.set_defaults(_train=run_label)
    s = sub.add_parser("layout", help="a new layout's whole model set (labelling stages + solver) in one budget")
    s.add_argument("--layout", required=True, help="layout name or .toml")
    s.add_argument("--from", dest="init_from", metavar="LAYOUT",
                   help="shipped layout whose models every stage starts from (e.g. cmu41 for a body set, "
                        "production for one with hands); without it, random weights in the same budget")
    s.add_argument("--minutes", type=float, default=55.0, help="budget of the whole set (default 55)")
    s.add_argument("--absent", default=ABSENT, metavar="SHARE,MOST",
                   help=f"share of the labellers' training frames that lack 1 to MOST body markers altogether "
                        f"(reduced sets, a marker that fell off; default {ABSENT}; 0,0 = off)")
    s.add_argument("--hard-poses", type=float, default=0.1, metavar="SHARE",
                   help="share of the labellers' motion segments that are kicks, crossed-leg turns, lying and "
                        "static calibration poses (default 0.1)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    s.add_argument("--out", default=None, help="model folder (default: the repository's models/)")
    s.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder (default checkpoints/)")
    s.add_argument("--eval-every", type=float, default=60.0, help="seconds between validation lines")
    s.set_defaults(_train=run_set)
    r = sub.add_parser("reexport", help="export a folder's labelling networks again from their own weights "
                                        "(today's graph, outputs checked equal)")
    r.add_argument("--models", default=None, help="model folder (default: the repository's models/)")
    r.set_defaults(_train=run_reexport)
    try:  # training/ is left out of the extension zip
        from ..training import solve_cli
    except ImportError:
        return
    solve_cli.add_parser(sub).set_defaults(_train=solve_cli.run)


def run(args) -> int:
    return args._train(args)


def _shares(text, n, flag, form):
    """``n`` comma-separated non-negative numbers, the last a share (0-1), or a RomoError."""
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or min(vals) < 0 or vals[-1] > 1:
        raise RomoError(f"{flag}: expected {form}, got {text!r}")
    return vals


def _size(text: str):
    """(width, layers) of --size WIDTH,LAYERS."""
    try:
        width, layers = (int(v) for v in text.split(","))
    except ValueError:
        raise RomoError(f"--size takes WIDTH,LAYERS (two whole numbers), got {text!r}") from None
    if width < 8 or width % 4 or not 1 <= layers <= 12:
        raise RomoError(f"--size: the width must be a multiple of 4 from 8 (the attention's 4 heads) and the "
                        f"layers 1 to 12, got {text!r}")
    return width, layers


def _absent(text):
    """--absent SHARE,MOST -> (share 0-1, most markers: a whole number), or a RomoError."""
    try:
        share, most = (float(v) for v in text.split(","))
    except ValueError:
        share = most = -1.0
    if not 0.0 <= share <= 1.0 or most < 0 or most != int(most) or (share > 0 and most < 1):
        raise RomoError(f"--absent: expected SHARE,MOST (a share 0-1, a whole number of markers), got {text!r}")
    return share, int(most)


def run_set(args) -> int:
    from ..training import import_torch
    import_torch(args.threads)
    from ..body.layouts import load_layout
    from ..training.layout_set import train_set
    layout = load_layout(args.layout)
    if args.minutes <= 0:
        raise RomoError(f"--minutes must be positive, got {args.minutes:g}")
    if args.init_from:
        load_layout(args.init_from)  # an unknown source is one line before anything trains
    from ..synth.motion import opt_in_weights
    opt_in_weights(0.0, args.hard_poses)  # a bad share too
    train_set(layout, args.minutes, args.init_from, args.out, args.checkpoints, args.seed,
              eval_every=args.eval_every, absent=_absent(args.absent), hard=args.hard_poses)
    return 0


def run_reexport(args) -> int:
    from ..training import import_torch
    import_torch(1)
    from ..constants import MODEL_DIR
    from ..training.reexport import reexport_label_nets
    folder = args.models or MODEL_DIR
    if not os.path.isdir(folder):
        raise RomoError(f"--models: no such folder {folder}")
    for name, worst in reexport_label_nets(folder):
        print(f"{name}: re-exported, outputs within {worst:.2g} of the file's")
    return 0


def _real_naming(args, layout) -> dict:
    """read_takes' naming options from --real-alias / --real-up-axis / --real-swapped."""
    from ..body.label_match import read_alias_file
    from ..dev.evaluation.label import parse_pairs
    naming = {"up_axis": args.real_up_axis}
    if args.real_alias:
        naming["aliases"] = read_alias_file(args.real_alias, layout)
    if args.real_swapped:
        naming["swapped"] = parse_pairs(args.real_swapped, layout, "--real-swapped", standard=False)
    return naming


def run_label(args) -> int:
    from ..training import import_torch
    import_torch(args.threads)
    from ..body.layouts import load_layout, with_placement_share
    from ..labelling.networks import SINGLE, stages
    from ..synth.motion import opt_in_weights
    from ..synth.takes import checked_rom_share
    from ..training.label import train_stage

    layout = with_placement_share(load_layout(args.layout), args.placement_share)
    wanted = stages(layout) if args.stages == "all" else [s.strip() for s in args.stages.split(",")]
    for s in wanted:
        if s not in stages(layout) + [SINGLE]:
            raise RomoError(f"stage {s!r} is not used by layout {layout.name!r} (it uses {', '.join(stages(layout))})")
    if args.no_local and set(wanted) & {"align", "seg"}:
        raise RomoError("--no-local ablates the labellers' local aggregation: use it with --stages body, hand or single")
    yaw = _shares(args.yaw_noise, 3, "--yaw-noise", "SD,SD_WIDE,SHARE (degrees, degrees, 0-1)")
    body_ctx = _shares(args.body_context, 2, "--body-context", "M,SHARE (metres, 0-1)")
    absent = _absent(args.absent)
    size = _size(args.size) if args.size else None
    if size and args.init_from:
        raise RomoError("--size trains a network of another size: it cannot start from --init-from's weights")
    opt_in_weights(args.acro, args.hard_poses)  # a bad share is refused before any stage trains
    checked_rom_share(args.rom_share, "--rom-share")  # a bad share is refused before any stage trains
    checked_rom_share(args.val_rom_share, "--val-rom-share")
    if not 0.0 <= args.real_share <= 1.0:
        raise RomoError(f"--real-share must be in 0..1, got {args.real_share}")
    from ..io.c3d_io import c3d_paths
    real = c3d_paths(args.real) if args.real else []
    naming = _real_naming(args, layout) if real else None
    from ..training.layout_set import source_recipe
    align = args.align or source_recipe(args.init_from)[0]
    for s in wanted:
        train_stage(layout, s, args.minutes, batch=args.batch, lr=args.lr, seed=args.seed,
                    out_dir=args.out, ckpt_dir=args.checkpoints, fresh=args.fresh,
                    eval_every=args.eval_every, align=align, tilt_prob=args.tilt_prob,
                    local=not args.no_local, yaw_noise=yaw, body_context=body_ctx, acro=args.acro, hard=args.hard_poses,
                    init_from=args.init_from, absent=absent, real_takes=real, real_share=args.real_share if real else 0.0,
                    real_naming=naming, size=size, rom=args.rom_share, val_rom=args.val_rom_share,
                    wrist=args.hand_wrist_labels,
                    **({} if args.hand_context is None else {"hand_context": args.hand_context}))
    return 0
