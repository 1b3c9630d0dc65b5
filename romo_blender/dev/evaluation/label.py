"""``eval label``: labelling quality against ground truth.

Sources: held-out synthetic takes (``--synth``: ``synth.generate_take`` with the given
noise and seeds; training uses ``sample_frames`` streams, never these takes) or a real
labelled C3D (``--c3d``: its labels are stripped, the points shuffled per frame, the take
labelled and compared with the file's labels).

Metrics (percent), over every present point sample:

* ``body_f1`` / ``hand_f1``: F1 macro-averaged over the layout's body / hand labels.
  For label j: TP = points of marker j labelled j; FP = other points (ghosts included)
  labelled j; FN = points of marker j given another label or null. Null is not a
  class of the average: a ghost or ``*`` point labelled null costs nothing, labelled
  as a marker it is a false positive of that marker.
* ``body_acc`` / ``hand_acc``: share of the points of body / hand markers that get their
  own label (null counts as wrong).
* ``null_acc``: share of true-null points (ghosts, ``*`` points, labels not in the layout)
  labelled null.

Hand keys are null for a layout without hands. Default: through tracklets;
``--per-frame``: the per-frame network labels only; ``--compare``: the rows of the
labelling table under ``rows``: per frame, tracklets on positions only, full tracklets, and
the rigid check's ablations (tracklets without it, per frame with it and no tracklets).
"""

import time
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from ...body.layouts import load_layout
from ...errors import RomoError
from ...labelling.networks import HEADINGS, KEY_RATE_HZ, PIPELINES, RETRY_MARGIN, default_headings, load_model, tracklet_defaults
from ...tracking.tracklets import add_tracklet_arguments, tracklet_params_from_args

HELP = "labelling F1/accuracy on held-out synthetic takes or a real labelled C3D"


def add_arguments(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--synth", action="store_true", help="held-out synthetic takes")
    src.add_argument("--c3d", metavar="FILE", nargs="+",
                     help="real labelled C3D files or folders of them (several: a per-take table too)")
    p.add_argument("--layout", default=None, help="layout (default: production for --synth, cmu41 for --c3d)")
    p.add_argument("--noise", default="production", help="noise preset of the synthetic takes")
    p.add_argument("--seeds", default="1000-1019", help="seed range A-B or comma list (default 1000-1019)")
    p.add_argument("--frames", type=int, default=1200, help="frames per synthetic take (default 1200)")
    p.add_argument("--acro", type=float, default=0.0, metavar="SHARE",
                   help="share of the synthetic motion that is acrobatics (flips, cartwheels; default 0)")
    p.add_argument("--hard-poses", type=float, default=0.0, metavar="SHARE",
                   help="share of the synthetic motion that is high kicks, crossed-leg turns, lying and static calibration poses (default 0)")
    p.add_argument("--rom", type=float, default=None, metavar="SECONDS",
                   help="range-of-motion takes instead (--synth; synth.rom, SECONDS long, --frames unused): "
                        "the ROM of the subject of each seed, the one `eval solve --calibrate` calibrates "
                        "that session from; labelled as ROMs (process --rom) unless --rom-as-take")
    p.add_argument("--rom-as-take", action="store_true",
                   help="with --rom: label the ROMs as any take (without a placement variant's ROM networks)")
    p.add_argument("--drop-markers", default=None, metavar="N|NAMES",
                   help="reduced marker sets (--synth): N random body markers per take (drawn from its "
                        "seed), or the named ones (comma list), absent for the whole take")
    p.add_argument("--per-frame", action="store_true", help="per-frame labels only (no tracklets)")
    p.add_argument("--compare", action="store_true",
                   help="rows per_frame, positions_only (lambda_fet 0), tracklets, tracklets_no_rigid and "
                        "per_frame_rigid from one network pass")
    p.add_argument("--models", default=None, help="model folder (default models/)")
    p.add_argument("--shuffle-seed", type=int, default=0, help="seed of the per-frame point shuffle (--c3d)")
    p.add_argument("--confusions", type=int, nargs="?", const=10, default=0, metavar="N",
                   help="list the N most frequent true -> predicted label pairs and their frame spans (default 10)")
    p.add_argument("--inject-swap", metavar="A,B", action="append", default=[],
                   help="swap two markers' labels for the whole take after the tracklets (the whole-take "
                        "checks off), then run the segment check (unless --no-segment-check) and the take "
                        "check: do they find them? Repeatable; 'all' = the "
                        "standard swaps (thigh/knee, shin/ankle, wrist markers, front/back waist, upper "
                        "arm/elbow, every left/right pair)")
    p.add_argument("--alias", metavar="FILE",
                   help="TOML file whose [aliases] table maps the file's label names to the layout's "
                        "(e.g. LIEL = \"LBEL\"), for a take of another naming (--c3d)")
    p.add_argument("--up-axis", default="auto", choices=("auto", "Z", "Y"),
                   help="the files' up axis, as the import's Up Axis (--c3d; some writers declare Z up "
                        "for a Y-up lab, the vicon53 takes among them)")
    p.add_argument("--shared-only", action="store_true",
                   help="score only the points of markers the file and the layout share (--c3d): a "
                        "marker the layout lacks is left out of the score instead of counted as a ghost")
    p.add_argument("--file-swapped", metavar="A,B", action="append", default=[],
                   help="the file names markers A and B the other way round from anatomy (and from its "
                        "lab's other takes): score its truth with the two exchanged (--c3d; repeatable; "
                        "report it beside the file's own naming)")
    p.add_argument("--truth-labels", action="store_true",
                   help="with --inject-swap: start from the true labels instead of the networks' "
                        "(the take check alone, in seconds)")
    p.add_argument("--headings", type=int, default=None,
                   help=f"heading candidates of the flip guard (default {HEADINGS} for heading-frame alignment "
                        "models, 1 for root-frame ones; 1 = alignment only)")
    p.add_argument("--retry-margin", type=float, default=RETRY_MARGIN,
                   help=f"a frame fitting this much below the batch's 90th percentile tries the other headings (default {RETRY_MARGIN}; <0 all)")
    p.add_argument("--align-key-hz", type=float, default=KEY_RATE_HZ, metavar="HZ",
                   help=f"the alignment network's key frames a second, slerped between where they agree "
                        f"(default {KEY_RATE_HZ:g}; 0 = every frame)")
    p.add_argument("--placement", default="auto", metavar="NAME",
                   help="auto (a layout's placement variant labels a take whose points fit it clearly "
                        "better), shipped, or a variant's name (models/variants/NAME) for every take")
    p.add_argument("--pipeline", choices=PIPELINES, default="romo",
                   help="romo (alignment, segmentation, part networks) or single (the one-network "
                        "baseline in the style of SOMA; train label --stages single)")
    add_tracklet_arguments(p)


def parse_seeds(text):
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-", 1)
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    if not out:
        raise RomoError(f"no seeds in {text!r}")
    return out


def f1_per_label(true, pred, labels):
    f1 = []
    for j in labels:
        tp = np.sum((pred == j) & (true == j))
        fp = np.sum((pred == j) & (true != j))
        fn = np.sum((pred != j) & (true == j))
        if tp + fp + fn:
            f1.append(2 * tp / (2 * tp + fp + fn))
    return 100.0 * float(np.mean(f1)) if f1 else None


def metrics(true, pred, layout):
    """true/pred int arrays of present points: layout index or -1 (null)."""
    out = {}
    for key, parts in (("body", ("body",)), ("hand", ("left_hand", "right_hand"))):
        labs = np.concatenate([layout.part_markers(p) for p in parts])
        if len(labs) == 0:
            out[f"{key}_f1"] = out[f"{key}_acc"] = None
            continue
        out[f"{key}_f1"] = f1_per_label(true, pred, labs)
        sel = np.isin(true, labs)
        out[f"{key}_acc"] = 100.0 * float(np.mean(pred[sel] == true[sel])) if sel.any() else None
    nul = true < 0
    out["null_acc"] = 100.0 * float(np.mean(pred[nul] == -1)) if nul.any() else None
    out["null_points"] = int(nul.sum())
    return out


def _shuffle(positions, truth, alias, rng):
    T, P = truth.shape
    perm = np.argsort(rng.random((T, P)), axis=1)
    rows = np.arange(T)[:, None]
    return positions[rows, perm], truth[rows, perm], alias[rows, perm]


COINCIDENT_M = 1e-4  # an unlabelled point this close to a labelled marker is that marker exported twice


def coincident_alias(positions, truth, radius=COINCIDENT_M):
    """int64 [T, P]: for an unlabelled (-1) point lying on a labelled marker's point of the
    same frame (HDM05 exports LFHD, CLAV and LFWT a second time as *0..*2), that marker's
    index; else -1."""
    T, P = truth.shape
    alias = np.full((T, P), -1, np.int64)
    for p in np.flatnonzero((truth == -1).any(0)):
        d = np.linalg.norm(positions[:, [p]] - positions, axis=-1)  # [T, P]
        d[:, p] = np.inf
        d = np.where(truth >= 0, np.nan_to_num(d, nan=np.inf), np.inf)
        q = d.argmin(1)
        hit = (truth[:, p] == -1) & (d[np.arange(T), q] < radius)
        alias[hit, p] = truth[hit, q[hit]]
    return alias


@dataclass
class Case:
    """One take to label blind and its truth (int64 [T, P]: marker, -1 null, -2 absent)."""

    capture: object
    truth: np.ndarray
    alias: Optional[np.ndarray] = None  # [T, P]: the marker an unlabelled duplicate point lies on, else -1


def load_cases(args):
    """(layout, [Case], description of the source) for ``--synth`` or ``--c3d`` arguments."""
    if args.synth:
        from ...synth.takes import generate_take
        from ...synth.motion import opt_in_weights
        layout = load_layout(args.layout or "production")
        acro, hard = args.acro, getattr(args, "hard_poses", 0.0)
        weights = opt_in_weights(acro, hard)
        drop = getattr(args, "drop_markers", None)
        rom = getattr(args, "rom", None)
        if rom is not None and (acro or hard):
            raise RomoError("--rom takes follow the ROM's own phases: they take no --acro or --hard-poses")
        as_take = getattr(args, "rom_as_take", False)
        if as_take and rom is None:
            raise RomoError("--rom-as-take labels --rom's ROM takes as any take: it goes with --rom SECONDS")
        cases = []
        for seed in parse_seeds(args.seeds):
            if rom is not None:
                take = rom_case(layout, seed, rom, args.noise)
            else:
                take = generate_take(layout, n_frames=args.frames, seed=seed, noise=args.noise, weights=weights)
                take.capture.name = f"seed{seed}"
            case = Case(take.capture, take.truth["point_marker"].astype(np.int64))
            cases.append(dropped(case, layout, drop, seed))
        return layout, cases, {"source": "synth", "noise": args.noise, "seeds": args.seeds, "takes": len(cases),
                               **({"acro": acro} if acro else {}), **({"hard_poses": hard} if hard else {}),
                               **({"drop_markers": drop} if drop else {}),
                               **({"rom_seconds": rom, "rom_as_take": as_take} if rom is not None else {})}
    for flag, what in (("drop_markers", "--drop-markers makes reduced sets of synthetic takes"),
                       ("rom", "--rom makes synthetic ROM takes")):
        if getattr(args, flag, None) is not None:
            raise RomoError(f"{what}: it goes with --synth")
    if getattr(args, "rom_as_take", False):
        raise RomoError("--rom-as-take labels --rom's ROM takes as any take: it goes with --synth --rom SECONDS")
    layout = load_layout(args.layout or "cmu41")
    cases, sources = [], []
    from ...body.label_match import read_alias_file
    aliases = read_alias_file(args.alias, layout) if getattr(args, "alias", None) else {}
    from ...io.c3d_io import c3d_paths
    renamed = parse_pairs(getattr(args, "file_swapped", []), layout, "--file-swapped", standard=False)
    for path in c3d_paths(args.c3d):
        case, source = c3d_case(path, layout, args.shuffle_seed, aliases, getattr(args, "shared_only", False),
                                getattr(args, "up_axis", "auto"))
        if renamed:
            case, source = file_swapped(case, layout, renamed), {**source, "file_swapped": [list(p) for p in renamed]}
        cases.append(case)
        sources.append(source)
    if len(sources) == 1:
        return layout, cases, sources[0]
    return layout, cases, {"source": "c3d", "takes": len(cases), "files": [s["source"] for s in sources]}


def rom_case(layout, seed: int, seconds: float, noise: str):
    """The ROM take of the subject of ``seed`` as ``eval solve --calibrate`` generates it (so
    its label scores are those of the ROM that session's chain calibrates from)."""
    from ...synth.rom import rom_take
    from ...synth.takes import seed_subject
    if not (np.isfinite(seconds) and seconds > 0):
        raise RomoError(f"--rom must be a positive number of seconds, got {seconds:g}")
    take = rom_take(layout, seed, seconds, noise=noise, subject=seed_subject(layout, seed))
    take.capture.name = f"rom{seed}"
    return take


def file_swapped(case: Case, layout, pairs) -> Case:
    """The case scored with each pair's two names exchanged in its truth (``--file-swapped``)."""
    def exchanged(marks):
        if marks is None:
            return None
        out = marks.copy()
        for a, b in pairs:
            ia, ib = layout.names.index(a), layout.names.index(b)
            out[marks == ia], out[marks == ib] = ib, ia
        return out
    return replace(case, truth=exchanged(case.truth), alias=exchanged(case.alias))


def dropped(case: Case, layout, spec: Optional[str], seed: int) -> Case:
    """The case with some body markers absent for the whole take (``--drop-markers``): ``spec``
    a count (random body markers, drawn from the seed) or a comma list of names; None: as is."""
    if not spec:
        return case
    body = [i for i, part in enumerate(layout.parts) if part == "body"]
    if str(spec).strip().isdigit():
        k = min(int(spec), len(body))
        gone = np.random.default_rng([seed, 7919]).choice(body, size=k, replace=False)
    else:
        names = [n.strip() for n in str(spec).split(",") if n.strip()]
        unknown = [n for n in names if n not in layout.names]
        if unknown:
            raise RomoError(f"--drop-markers: {', '.join(unknown)} not in layout {layout.name}")
        gone = [layout.names.index(n) for n in names]
    hit = np.isin(case.truth, gone)
    case.capture.positions = np.where(hit[..., None], np.nan, case.capture.positions).astype(
        case.capture.positions.dtype)
    return replace(case, truth=np.where(hit, -2, case.truth))


def c3d_case(path, layout, shuffle_seed, aliases=None, shared_only=False, up_axis="auto"):
    """(Case, source description) of one real labelled take: labels stripped, points shuffled.
    ``aliases`` renames the file's labels first; ``shared_only`` leaves the points of markers
    the layout lacks out of the score (absent in the truth) instead of counting them as ghosts."""
    from ...io.c3d_io import read_c3d
    from ...io.capture import Capture
    cap = read_c3d(path, up_axis=up_axis)
    from ...body.label_match import marker_name
    labels = [marker_name(l, layout, aliases) or l for l in cap.labels]
    idx = {n: i for i, n in enumerate(layout.names)}
    unknown = -2 if shared_only else -1
    truth_col = np.array([idx.get(l, -1 if l.startswith("*") or not l else unknown) for l in labels],
                         dtype=np.int64)
    missing = [n for n in layout.names if n not in labels]
    if len(missing) == layout.n_markers:
        raise RomoError(f"no label of layout {layout.name!r} in the file", path)
    vis = np.isfinite(cap.positions).all(2)
    truth = np.where(vis, truth_col[None], -2)
    # -2 also marks a shared-only run's unscored markers: absent for the score, present for the labeller
    alias = coincident_alias(np.asarray(cap.positions), truth)
    pos, truth, alias = _shuffle(cap.positions, truth, alias, np.random.default_rng(shuffle_seed))
    blind = Capture(positions=pos, labels=[f"*{i}" for i in range(pos.shape[1])], frame_rate=cap.frame_rate,
                    name=cap.name)
    return Case(blind, truth, alias if (alias >= 0).any() else None), {"source": path,
                                          "coincident_points": int((alias >= 0).sum()),
                                          "unlabelled_or_unknown_points": sum(1 for l in labels if l not in idx),
                                          "layout_markers_absent": missing}


def label_cases(cases, layout, **opts):
    """Per-frame LabelResults of every case and the seconds the networks took."""
    from ...labelling.networks import label_capture
    t = time.time()
    results = [label_capture(c.capture, layout, per_frame=True, **opts) for c in cases]
    return results, time.time() - t


def through_tracklets(case, result, params, layout=None):
    """Tracklet labels [T, P] of a case from its per-frame result (as label_capture does;
    with ``layout`` the take check runs too)."""
    return relabelled(case, result, params, layout).labels


def relabelled(case, result, params, layout=None):
    """The LabelResult through tracklets (its ``take_swaps`` say what the take check did)."""
    from ...labelling.networks import through_tracklets as relabel
    return relabel(case.capture, result, params, layout=layout)


def _name(case, i):
    return case.capture.name or f"take{i}"


def confusions(cases, labels, layout, top: int) -> list:
    """The ``top`` most frequent true -> predicted label pairs among the errors, each with
    its sample count and frame spans (runs of frames, gaps of up to 5 frames joined)."""
    from collections import Counter, defaultdict
    names = list(layout.names)
    count, frames = Counter(), defaultdict(list)
    for i, (case, lab) in enumerate(zip(cases, labels)):
        pred = as_one(case.truth, case.alias, lab) if case.alias is not None else np.asarray(lab)
        wrong = (case.truth != -2) & (pred != case.truth) & ((case.truth >= 0) | (pred >= 0))
        t, p = np.nonzero(wrong)
        for f, true, got in zip(t, case.truth[t, p], pred[t, p]):
            key = (names[true] if true >= 0 else "ghost", names[got] if got >= 0 else "null")
            count[key] += 1
            frames[key].append((i, int(f)))
    out = []
    for (true, got), n in count.most_common(top):
        spans = []
        for take, f in sorted(set(frames[(true, got)])):
            if spans and spans[-1][0] == take and f - spans[-1][2] <= 6:
                spans[-1][2] = f
            else:
                spans.append([take, f, f])
        spans.sort(key=lambda s: s[1] - s[2])  # longest first
        out.append({"true": true, "predicted": got, "samples": n, "spans": len(spans),
                    "longest_spans": [f"{_name(cases[k], k)}:{a}-{b}" for k, a, b in spans[:5]]})
    return out


def _whole_take_checked(positions, labels, layout, params):
    """(labels, swaps) after the whole-take checks as the pipeline runs them with the take
    check on: the segment check (where ``params`` has it on), then the take check."""
    from ...labelling.networks import segment_checked, take_checked
    swaps = []
    if params.segment_check:
        labels, swaps = segment_checked(positions, labels, layout)
    labels, more = take_checked(positions, labels, layout, params.take_check_threshold)
    return labels, swaps + more


def injected_swaps(cases, cleans, params, layout, pairs) -> dict:
    """For each take and pair A,B: its labels (``cleans``: through tracklets with the whole-take
    checks off, or the truth), A and B exchanged for the whole take, then the segment check (unless
    --no-segment-check) and the take check: did they give them back? ``clean_changed``: takes whose
    labels the checks changed with nothing injected."""
    rows, restored, changed = [], 0, []
    for i, (case, clean) in enumerate(zip(cases, cleans)):
        positions = np.where(np.isfinite(case.capture.positions), case.capture.positions, np.nan)
        _, swaps = _whole_take_checked(positions, clean, layout, params)
        if swaps:
            changed.append(f"{_name(case, i)}: " + ", ".join(f"{s.a},{s.b}" for s in swaps))
        for a, b in pairs:
            ia, ib = layout.index(a), layout.index(b)
            bad = clean.copy()
            bad[clean == ia], bad[clean == ib] = ib, ia
            fixed, swaps = _whole_take_checked(positions, bad, layout, params)
            ok = bool((fixed == clean).all())
            restored += ok
            rows.append({"take": _name(case, i), "pair": f"{a},{b}", "restored": ok,
                         "swaps": [f"{s.a},{s.b}" for s in swaps],
                         "body_f1_injected": round(score([case], [bad], layout)["body_f1"], 3),
                         "body_f1_after": round(score([case], [fixed], layout)["body_f1"], 3)})
    missed = [r for r in rows if not r["restored"]]
    return {"restored": restored, "injected": len(rows), "clean_takes": len(cases),
            "clean_changed": changed, "missed": [f"{r['take']}: {r['pair']} -> {r['swaps']}" for r in missed],
            "rows": rows}


# The whole-take swaps (#18): thigh/knee, shin/ankle, the two wrist markers, front/back
# waist, upper arm/elbow (both sides), then every left/right pair of one body marker.
STANDARD_SWAPS = (("THI", "KNE"), ("SHN", "ANK"), ("WRA", "WRB"), ("FWT", "BWT"), ("UPA", "ELB"))


def standard_pairs(layout) -> list:
    names = set(layout.names)
    pairs = [(s + a, s + b) for a, b in STANDARD_SWAPS for s in "LR" if s + a in names and s + b in names]
    body = [n for n, part in zip(layout.names, layout.parts) if part == "body"]
    return pairs + [(n, "R" + n[1:]) for n in body if n.startswith("L") and "R" + n[1:] in names]


def parse_pairs(items, layout, option="--inject-swap", standard: bool = True) -> list:
    """Marker pairs from "A,B" items, checked against the layout; "all" the standard swaps
    where ``standard`` (an injection), refused where not (a file's own naming)."""
    pairs = []
    for item in items:
        if item == "all":
            if not standard:
                raise RomoError(f"{option} takes marker pairs A,B, not 'all'")
            pairs += standard_pairs(layout)
            continue
        names = [n.strip() for n in item.split(",")]
        if len(names) != 2 or names[0] == names[1]:
            raise RomoError(f"{option} takes two different marker names A,B, got {item!r}")
        for n in names:
            if n not in layout.names:
                raise RomoError(f"{option}: {n!r} is not a marker of layout {layout.name!r}")
        pairs.append(tuple(names))
    return pairs


def rigid_checked(case, result, params):
    """Per-frame labels [T, P] after the rigid check alone (no tracklets), for the ablation rows."""
    from ...tracking.rigid_check import rigid_relabel
    return rigid_relabel(case.capture.positions, result.labels, result.scores.shape[2] - 1,
                         params.rigid_params())[0]


def as_one(truth, alias, pred):
    """Predictions with each duplicate point and its marker's point scored as one: where the
    label went to the duplicate and not to the marker's point, the two swap."""
    pred = np.array(pred)
    T, P = truth.shape
    inv = np.full((T, int(truth.max(initial=0)) + 1), -1, np.int64)
    r, c = np.nonzero(truth >= 0)
    inv[r, truth[r, c]] = c
    r, c = np.nonzero(alias >= 0)
    o = inv[r, alias[r, c]]
    sw = (o >= 0) & (pred[r, c] == alias[r, c])
    sw[sw] &= pred[r[sw], o[sw]] != alias[r[sw], c[sw]]
    pred[r[sw], c[sw]], pred[r[sw], o[sw]] = pred[r[sw], o[sw]], alias[r[sw], c[sw]]
    return pred


def score(cases, labels, layout) -> dict:
    present = [c.truth != -2 for c in cases]
    true = np.concatenate([c.truth[m] for c, m in zip(cases, present)])
    pred = np.concatenate([np.asarray(l)[m] for l, m in zip(labels, present)])
    out = metrics(true, pred, layout)
    if any(c.alias is not None for c in cases):  # strict above; duplicates as one point beside it
        one = np.concatenate([(as_one(c.truth, c.alias, l) if c.alias is not None else np.asarray(l))[m]
                              for c, l, m in zip(cases, labels, present)])
        out["coincident_as_one"] = {k: v for k, v in metrics(true, one, layout).items() if k != "null_points"}
    return out


def run(args) -> dict:
    t0 = time.time()
    layout, cases, source = load_cases(args)
    pairs = parse_pairs(args.inject_swap, layout)  # a bad name fails before the networks run
    if pairs and (args.per_frame or args.compare):
        raise RomoError("--inject-swap tests the take check, which runs after the tracklets: "
                        "drop --per-frame / --compare")
    params = tracklet_params_from_args(args, tracklet_defaults(layout, args.models))
    if args.truth_labels:
        if not pairs:
            raise RomoError("--truth-labels goes with --inject-swap")
        cleans = [np.where(c.truth >= 0, c.truth, -1) for c in cases]
        return {"layout": layout.name, **source, "truth_labels": True,
                "take_check_threshold": params.take_check_threshold,
                "injected_swaps": injected_swaps(cases, cleans, params, layout, pairs),
                "seconds": round(time.time() - t0, 1)}
    results, label_s = label_cases(cases, layout, model_dir=args.models, headings=args.headings,
                                   retry_margin=args.retry_margin, pipeline=args.pipeline,
                                   placement=args.placement, align_key_hz=args.align_key_hz,
                                   rom=getattr(args, "rom", None) is not None and not getattr(args, "rom_as_take", False))
    frames = sum(c.capture.n_frames for c in cases)
    headings = args.headings if args.headings is not None or args.pipeline != "romo" else \
        default_headings(load_model(layout, "align", args.models)[1])
    common = {"layout": layout.name, "frames": frames, **source, "pipeline": args.pipeline, "headings": headings,
              "retry_margin": args.retry_margin, "align_key_hz": args.align_key_hz, "label_fps": round(frames / max(label_s, 1e-9), 1)}
    per_frame = score(cases, [r.labels for r in results], layout)
    if args.compare:  # the labelling table's rows from one network pass
        rows = {"per_frame": per_frame}
        for name, p in (("positions_only", replace(params, lambda_fet=0.0)), ("tracklets", params),
                        ("tracklets_no_rigid", replace(params, rigid=False)),
                        ("tracklets_take_check", replace(params, take_check=True))):
            rows[name] = score(cases, [through_tracklets(c, r, p, layout) for c, r in zip(cases, results)], layout)
        rows["per_frame_rigid"] = score(cases, [rigid_checked(c, r, params) for c, r in zip(cases, results)], layout)
        return {**common, "tracklets": vars(params), "rows": rows, "seconds": round(time.time() - t0, 1)}
    if args.per_frame:
        labels = [r.labels for r in results]
        out = {**per_frame, "per_frame": True, "tracklets": None}
    else:
        t = time.time()
        relabels = [relabelled(c, r, params, layout) for c, r in zip(cases, results)]
        labels = [r.labels for r in relabels]
        common["label_fps"] = round(frames / max(label_s + time.time() - t, 1e-9), 1)
        out = {**score(cases, labels, layout), "per_frame": False, "tracklets": vars(params),
               "take_swaps": [f"{_name(c, i)}: " + (f"{s.kind} {s.a} ({s.frames})"
                                                    if s.kind in ("filled", "contested") else f"{s.a},{s.b}")
                              for i, (c, r) in enumerate(zip(cases, relabels)) for s in r.take_swaps]}
    # the takes labelled without the hand networks (no finger markers found)
    out["fingerless_takes"] = [_name(c, i) for i, (c, r) in enumerate(zip(cases, results)) if not r.hands]
    # the takes a placement variant labelled (placement_variants), with its name
    variant = [r.placement.variant if r.placement is not None else None for r in results]
    out["placement_variant_takes"] = {_name(c, i): v for i, (c, v) in enumerate(zip(cases, variant)) if v}
    if len(cases) > 1:  # the per-take table
        out["per_take"] = []
        for i, (c, lab) in enumerate(zip(cases, labels)):
            one = score([c], [lab], layout)
            row = {"take": _name(c, i), "frames": c.capture.n_frames, "body_f1": round(one["body_f1"], 3)}
            if variant[i]:
                row["placement"] = variant[i]
            if one.get("hand_f1") is not None:
                row["hand_f1"] = round(one["hand_f1"], 3)
            if "coincident_as_one" in one:
                row["body_f1_as_one"] = round(one["coincident_as_one"]["body_f1"], 3)
            out["per_take"].append(row)
    if args.confusions:
        out["confusions"] = confusions(cases, labels, layout, args.confusions)
    if pairs:
        off = replace(params, take_check=False, segment_check=False)
        cleans = [through_tracklets(c, r, off) for c, r in zip(cases, results)]
        out["injected_swaps"] = injected_swaps(cases, cleans, params, layout, pairs)
    return {"layout": layout.name, **out, **common, "seconds": round(time.time() - t0, 1)}
