"""``eval solve``: solving accuracy (MPJPE cm, MPJRE deg; body = the 22 body joints, hand =
the 30 finger joints) on synthetic held-out takes, the jitter table of the paper for the
default solve (hybrid IK + marker refinement), the paper's hybrid solver alone, the solver
without FK correction and the optimisation baseline, and on a
real labelled C3D (no ground-truth skeleton) the marker residual, bone-length constancy
and flip frames. ``calibrated_*`` keys: the default solve given each subject's true
skeleton and marker placement, the floor that the placement (1-2 cm per marker, unknown
per take) leaves to any solver without a subject calibration.

Synthetic takes are labelled perfectly (each sample keeps the marker it came from), so
the numbers measure solving alone; production noise keeps occlusion (filled before
solving), shifts and measurement noise. The baseline solves on the same estimated
skeleton as the hybrid solver (a classic solver's subject calibration), with the
layout's marker placement re-calibrated per take.
"""

import os
import time

import numpy as np

from ...constants import SHARED_DATA
from ...errors import RomoError
from ...solving.params import SolveParams
from ...synth.takes import NoiseConfig

HELP = "solver accuracy: MPJPE/MPJRE on synthetic takes, jitter table, real-C3D residuals and flips"

JITTER_LEVELS = ("0", "0.2", "0.5", "1.0")
# solve: the default output (hybrid IK + marker refinement); hybrid: the paper's solve alone;
# no_fk: hybrid without FK correction; baseline: optimisation only; calibrated: the default
# solve given the subject's true skeleton and marker placement (what a perfect subject
# calibration would give: the floor of what placement leaves unobservable; not a method)
METHODS = ("solve", "hybrid", "no_fk", "baseline")
CALIBRATED = "calibrated"
REAL_C3D = os.path.join(SHARED_DATA, "c3d", "real", "cmu_85_02.c3d")
# The evaluation fills every gap the generator makes (NoiseConfig.max_gap, 200 frames), as its
# numbers were measured; process and the sidebar fill SolveParams().max_fill_gap.
EVAL_SOLVE = SolveParams(max_fill_gap=NoiseConfig.max_gap)


def add_arguments(p):
    p.add_argument("--layout", default="production", help="layout of the synthetic takes (default production)")
    p.add_argument("--takes", type=int, default=2, help="held-out synthetic takes per setting (default 2)")
    p.add_argument("--frames", type=int, default=480, help="frames per take (default 480)")
    p.add_argument("--seed", type=int, default=900_000, help="first held-out seed (training never uses these)")
    p.add_argument("--no-jitter", action="store_true", help="skip the jitter table")
    p.add_argument("--no-baseline", action="store_true", help="skip the optimisation baseline (slow)")
    p.add_argument("--real", default=None, metavar="LABELLED.c3d",
                   help=f"real labelled C3D for residuals/flips (default {REAL_C3D} when present; 'none' skips)")
    p.add_argument("--real-layout", default="cmu41", help="layout of --real (default cmu41)")
    p.add_argument("--c3d", default=None, metavar="RAW.c3d",
                   help="run the whole chain (label, tracklets, fill, solve) on a raw file with --real-layout")
    p.add_argument("--models", default=None, help="model folder (default: the repository's models/)")
    p.add_argument("--calibrate", action="store_true",
                   help="sessions of unseen subjects instead: a ROM take calibrated into a subject, then --takes "
                        "takes of that subject solved per take (the plain keys), with the true calibration "
                        "(calibrated_*), with the subject (subject_*) and with the true one as a subject "
                        "(subject_oracle_*); calibration_* are the calibration's errors (dev/evaluation/subject.py)")
    p.add_argument("--subjects", type=int, default=2,
                   help="with --calibrate: sessions (subjects --seed...) (default 2; 0: only --calibrate-real)")
    p.add_argument("--rom-seconds", type=float, default=30.0, help="with --calibrate: ROM length (default 30 s)")
    p.add_argument("--labeller", action="store_true",
                   help="with --calibrate: also through the project's labeller and tracklets (chain_* keys; "
                        "with --calibrate-real each take's body label F1 before / after the subject check)")
    p.add_argument("--calibrate-real", nargs="+", default=None, metavar="LABELLED.c3d",
                   help="with --calibrate: real labelled takes (--real-layout) calibrated from their first 30 s and "
                        "solved whole (real_subject rows)")
    p.add_argument("--acro", type=float, default=0.0, metavar="SHARE",
                   help="also solve takes whose motion is this share acrobatics (flips, cartwheels; acro_* "
                        "keys with their flip frames per take; default 0 = off)")


# ---------------------------------------------------------------- synthetic


def labelled_truth_markers(take):
    """Measured markers [T, M, 3] of a synthetic take, perfectly labelled (NaN = missing)."""
    tr = take.truth
    T, M = tr["markers"].shape[:2]
    X = np.full((T, M, 3), np.nan)
    pm = tr["point_marker"].astype(np.int64)
    t, c = np.nonzero(pm >= 0)
    X[t, pm[t, c]] = take.capture.positions[t, c]
    return X


def _wrist_of_joints():
    """Index of each joint's wrist (itself for body joints): hand errors relative to it."""
    from ...body.skeleton import JOINT_NAMES, N_BODY
    wrist = {side: JOINT_NAMES.index(f"{side}_wrist") for side in ("left", "right")}
    return np.array([j if j < N_BODY else wrist[n.split("_")[0]] for j, n in enumerate(JOINT_NAMES)])


def pose_errors(local_rot, joint_pos, truth):
    """(position error cm [T, J], rotation error deg [T, J], wrist-relative position error
    cm [T, J]: each hand joint's offset from its wrist against the truth's, so the body's
    wrist error is left out; body joints 0)."""
    from ...body.rotations import rotation_error_deg, rotvec_to_matrix
    tp = truth["joint_positions"]
    e_pos = np.linalg.norm(joint_pos - tp, axis=-1) * 100.0
    e_rot = rotation_error_deg(local_rot, rotvec_to_matrix(truth["local_rotvecs"].astype(np.float64)))
    w = _wrist_of_joints()
    e_rel = np.linalg.norm((joint_pos - joint_pos[:, w]) - (tp - tp[:, w]), axis=-1) * 100.0
    return e_pos, e_rot, e_rel


def pose_summary(e_pos, e_rot, e_rel):
    from ...body.skeleton import N_BODY
    return {"body_mpjpe_cm": float(e_pos[:, :N_BODY].mean()), "hand_mpjpe_cm": float(e_pos[:, N_BODY:].mean()),
            "body_mpjre_deg": float(e_rot[:, :N_BODY].mean()), "hand_mpjre_deg": float(e_rot[:, N_BODY:].mean()),
            "hand_wrist_relative_mpjpe_cm": float(e_rel[:, N_BODY:].mean())}


def filled_truth_markers(take, layout):
    """What every solve of a synthetic take starts from: (X [T, M, 3] its perfectly labelled
    measured markers, NaN = missing; measured [T, M]; X gap-filled; visible [T, M] after
    the fill)."""
    from ...solving.gap_fill import fill_markers
    X = labelled_truth_markers(take)
    meas = np.isfinite(X).all(-1)
    Xf, _, _ = fill_markers(X, layout, measured=meas, max_fill_gap=EVAL_SOLVE.max_fill_gap)
    return X, meas, Xf, np.isfinite(Xf).all(-1)


def solve_take(take, layout, model, methods=METHODS):
    """Errors of each method on one synthetic take: {method: (e_pos, e_rot, seconds)}."""
    from ...solving.baseline import fit_take
    from ...body.skeleton import forward_kinematics
    from ...solving.solve import REFINE_ITERS, solve_markers
    X, meas, Xf, vis = filled_truth_markers(take, layout)
    out = {}
    res = None
    for m in methods:
        t0 = time.perf_counter()
        if m in ("solve", "hybrid", "no_fk", CALIBRATED):
            truth = dict(offsets=take.truth["bone_offsets"], marker_offsets=take.truth["marker_offsets"]) \
                if m == CALIBRATED else {}
            r = solve_markers(Xf, vis, layout, model, fk_correction=(m != "no_fk"), frame_rate=take.capture.frame_rate,
                              refine_iters=0 if m in ("hybrid", "no_fk") else REFINE_ITERS, measured=meas, **truth)
            res = r if m == "hybrid" else res
            out[m] = pose_errors(r.local_rot, r.joint_positions, take.truth) + (time.perf_counter() - t0,)
        elif m == "baseline":
            skel = res.skeleton if res is not None else solve_markers(Xf, vis, layout, model).skeleton
            root, L, _ = fit_take(X, meas, layout, skel)
            _, P = forward_kinematics(L, skel.offsets, root)
            out[m] = pose_errors(L, P, take.truth) + (time.perf_counter() - t0,)
    return out


class TakeSolvers:
    """The solver each synthetic take gets in the product (solving.solver_choice: the shipped one,
    or a placement variant's where the labelling's probe chooses it), each loaded once."""

    def __init__(self, layout, model_dir=None):
        self.layout, self.model_dir, self.loaded, self.counts = layout, model_dir, {}, {}
        self.last = None  # the name of the solver the last take got

    def __call__(self, take):
        from ...solving.solve import SolverModel
        from ...solving.solver_choice import choice_name, solver_folders
        folders, choice = solver_folders(labelled_truth_markers(take), self.layout, self.model_dir)
        key = tuple(folders) if isinstance(folders, list) else folders
        if key not in self.loaded:
            self.loaded[key] = SolverModel(self.layout, folders)
        self.last = name = choice_name(choice)
        self.counts[name] = self.counts.get(name, 0) + 1
        return self.loaded[key]


def acrobatic(layout, model, share, n_takes, frames, seed):
    """The default solve on production-noise takes with ``share`` acrobatics: pose errors
    and flip frames per take (turning the body over is where a body frame can fail)."""
    from ...synth.motion import acro_weights
    from ...solving.solve import flip_frames, solve_markers
    from ...synth.takes import generate_take
    errors, flips = ([], [], []), []
    for k in range(n_takes):
        take = generate_take(layout, frames, seed=seed + k, noise="production", weights=acro_weights(share))
        _, meas, Xf, vis = filled_truth_markers(take, layout)
        r = solve_markers(Xf, vis, layout, model(take), frame_rate=take.capture.frame_rate, measured=meas)
        for a, e in zip(errors, pose_errors(r.local_rot, r.joint_positions, take.truth)):
            a.append(e)
        flips.append(flip_frames(r))
    return {**pose_summary(*(np.concatenate(a) for a in errors)), "flip_frames_per_take": float(np.mean(flips))}


def synthetic(layout, model, noise, n_takes, frames, seed, methods, log=None):
    from ...synth.takes import generate_take
    acc = {m: ([], [], []) for m in methods}
    secs = {m: 0.0 for m in methods}
    n = 0
    for k in range(n_takes):
        take = generate_take(layout, frames, seed=seed + k, noise=noise)
        for m, (*errors, s) in solve_take(take, layout, model(take), methods).items():
            for a, e in zip(acc[m], errors):
                a.append(e)
            secs[m] += s
        n += frames
    out = {m: pose_summary(*(np.concatenate(a) for a in acc[m])) for m in methods}
    for m in methods:
        out[m]["frames_per_s"] = n / max(secs[m], 1e-9)
    if log:
        log(f"  {noise}: " + "; ".join(f"{m} body {v['body_mpjpe_cm']:.3f} cm" for m, v in out.items()))
    return out


# ---------------------------------------------------------------- real


def real_metrics(path, layout_name, model_dir=None):
    from ...io.c3d_io import read_c3d
    from ...solving.solve import solve_capture
    cap = read_c3d(path)
    res = solve_capture(cap, layout_name, EVAL_SOLVE, model_dir=model_dir)
    return _real_summary(res, layout_name)


def _real_summary(res, layout_name):
    from ...body.skeleton import N_BODY
    from ...solving.solve import flip_frames, marker_residuals
    resid = marker_residuals(res, layout_name)
    # bone-length constancy: the solve's FK lengths (constant by construction) and the
    # network's per-frame joint estimates, which the averaged skeleton replaces
    par = np.asarray(res.skeleton.parents)
    kids = np.flatnonzero(par >= 0)
    fk_len = np.linalg.norm(res.joint_positions[:, kids] - res.joint_positions[:, par[kids]], axis=-1)
    est = res.estimated_joints
    body = kids[kids < N_BODY]
    est_len = np.linalg.norm(est[:, body] - est[:, par[body]], axis=-1)
    return {"marker_residual_cm": float(np.nanmean(resid) * 100),
            "marker_residual_p95_cm": float(np.nanpercentile(resid, 95) * 100),
            "flip_frames": flip_frames(res),
            "body_flip_frames": flip_frames(res, joints=slice(0, N_BODY)),  # the fingers left out
            "flip_repaired_frames": int(res.metrics.get("repaired_frames", 0)),
            "bone_length_std_cm": float(fk_len.std(0).max() * 100),
            "estimated_bone_length_std_cm": float(est_len.std(0).mean() * 100),
            "real_frames": res.n_frames, "real_frames_per_s": float(res.metrics["frames_per_s"])}


def chain_metrics(path, layout_name):
    """Raw C3D through the project's labeller and tracklets, then fill and solve."""
    from ...labelling.networks import tracklet_defaults
    from ...pipeline import process_take
    take = process_take(path, layout_name, tracklet_defaults(layout_name), EVAL_SOLVE, null_threshold=0.0)
    out = _real_summary(take.solved, layout_name)
    out["chain_markers_present_percent"] = take.markers_present_percent()
    return out


# ---------------------------------------------------------------- command


def calibration_run(args, layout, model, out, log) -> dict:
    from .subject import real_subject_metrics, session_metrics
    if args.subjects < (0 if args.calibrate_real else 1) or args.takes < 1:
        raise RomoError(f"--subjects (0 only with --calibrate-real) and --takes must be at least 1, got "
                        f"{args.subjects} and {args.takes}")
    out["seed"] = args.seed
    if args.subjects:
        out.update(session_metrics(layout, model, args.seed, args.subjects, args.takes, args.frames,
                                   args.rom_seconds, log=log))
    if args.labeller and args.subjects:
        out.update(session_metrics(layout, model, args.seed, args.subjects, args.takes, args.frames, args.rom_seconds,
                                   labeller=True, log=log))
    if args.calibrate_real:
        missing = [p for p in args.calibrate_real if not os.path.isfile(p)]
        if missing:
            raise RomoError("file not found", missing[0])
        out["real_subject"] = real_subject_metrics(args.calibrate_real, args.real_layout, args.models,
                                                   labeller=args.labeller)
    return out


def run(args) -> dict:
    from ...body.layouts import load_layout
    layout = load_layout(args.layout)
    model = TakeSolvers(layout, args.models)  # per take as the product chooses (solver_choice)
    methods = ("solve", "hybrid", "no_fk") + (() if args.no_baseline else ("baseline",))
    log = None if args.json else (lambda s: print(s, flush=True))
    out = {"layout": layout.name, "takes": args.takes, "frames": args.frames,
           "hands_solved": any(p != "body" for p in layout.parts)}  # else the fingers stay at rest
    if args.calibrate:
        return calibration_run(args, layout, model, out, log)
    prod = synthetic(layout, model, "production", args.takes, args.frames, args.seed, methods + (CALIBRATED,), log)
    out.update(prod["solve"])
    out["solve_frames_per_s"] = prod["solve"]["frames_per_s"]
    out["solvers"] = dict(model.counts)  # takes per solver (shipped, or a placement variant's)
    for m in methods[1:] + (CALIBRATED,):
        for k, v in prod[m].items():
            out[f"{m}_{k}"] = v
    if not args.no_jitter:
        for lvl in JITTER_LEVELS:
            noise = "clean" if lvl == "0" else f"jitter-{lvl}"
            res = synthetic(layout, model, noise, args.takes, args.frames, args.seed + 100, methods, log)
            for m in methods:
                out[f"jitter_{lvl}_{m}_body_mpjpe_cm"] = res[m]["body_mpjpe_cm"]
            out[f"jitter_{lvl}_hybrid_beats_no_fk_and_baseline"] = bool(all(
                res["hybrid"]["body_mpjpe_cm"] < res[m]["body_mpjpe_cm"] for m in methods[2:]))
    if args.acro:
        if not 0 < args.acro < 1:
            raise RomoError(f"--acro must be between 0 and 1, got {args.acro}")
        for k, v in acrobatic(layout, model, args.acro, args.takes, args.frames, args.seed + 200).items():
            out[f"acro_{k}"] = v
    real = None if (args.real or "").lower() == "none" else (args.real or (REAL_C3D if os.path.isfile(REAL_C3D) else None))
    out["marker_residual_cm"], out["flip_frames"] = None, None
    if real:
        if not os.path.isfile(real):
            raise RomoError("file not found", real)
        r = real_metrics(real, args.real_layout, args.models)
        out.update({k: v for k, v in r.items()})
        out["real_take"] = os.path.basename(real)
    if args.c3d:
        for k, v in chain_metrics(args.c3d, args.real_layout).items():
            out[f"chain_{k}" if not k.startswith("chain_") else k] = v
    return out
