"""``eval solve --calibrate``: the subject calibration measured on sessions of unseen subjects.

A session is one generated performer (the subject of seed ``s``): a ROM take (synth.rom,
production noise) and ``takes`` performance takes of the same person (their motions from
seeds ``s + 100000 * (i + 1)``). The ROM is calibrated (solving.calibration) from its true
labels, or with ``labeller`` from the project's labeller and tracklets, and every take is
solved four ways: today's per-take solve (the plain keys), today's solve handed the true
calibration (``calibrated_*``), the solve with the calibrated subject (``subject_*``) and the
same subject solve handed the true calibration (``subject_oracle_*``, what a perfect
calibration would give). The subject way is the product's: ``solve_capture`` with the
subject (gap fill, the outlier passes); through the labeller it is the subject check's own
solve, of the checked labels, as ``process --subject`` solves them. Through the labeller the
oracle solves the checked labels too, the other two the labeller's own. The calibration's own errors are ``calibration_*`` (bone lengths
and marker offsets against the subject's truth, mm), next to the per-take estimate's
(``take_*``: the networks' averaged bones and the median-calibrated offsets). ``subjects``
(``chain_subjects``) lists each session on its own (subject_row): a subject placed as another
lab places the set can move a mean by itself.

Real takes (``real_subject_metrics``): calibrated from their own first 30 s, then solved
whole: marker residual and flip frames beside today's per-take solve.
"""

import os
import time

import numpy as np

from ...body.skeleton import N_BODY
from ...io.capture import Capture
from ...labelling.labelled_take import DEFAULT_NULL_THRESHOLD
from ...solving.calibration import calibrate
from ...solving.solve import (SUBJECT_REFINEMENT, calibrate_marker_offsets, solve_capture, solve_markers,
                              subject_options)
from ...synth.rom import ROM_SECONDS, rom_take
from ...synth.takes import generate_take, seed_subject
from .solve import CALIBRATED, EVAL_SOLVE, filled_truth_markers, labelled_truth_markers, pose_errors, pose_summary

TAKE_SEED_STEP = 100_000
REAL_CALIBRATION_S = 30.0
WAYS = ("take", CALIBRATED, "subject", "subject_oracle")


def truth_capture(take, layout) -> Capture:
    """A synthetic take labelled with its truth (each sample keeps the marker it came from)."""
    return Capture(positions=labelled_truth_markers(take).astype(np.float32), labels=list(layout.names),
                   frame_rate=take.capture.frame_rate)


def labelled_capture(take, layout, subject=None, is_rom: bool = False):
    """A synthetic take through the project's labeller and tracklets (no truth used): its
    labelled markers, and with a calibrated ``subject`` also the markers after the subject
    check (pipeline.subject_check, as ``process --subject`` labels) as a second Capture, the
    label scores and the check's subject solve of those labels (what ``process --subject``
    returns). ``is_rom``: the take is labelled as a ROM (``process --rom``)."""
    from ...labelling.labelled_take import assemble
    from ...labelling.networks import tracklet_defaults
    from ...pipeline import process_take, subject_check
    from ...solving.solver_choice import choice_name
    out = process_take(take.capture, layout, tracklet_defaults(layout), solve=False, rom=is_rom)
    if subject is None:
        return out.take.markers
    labels, _, solved = subject_check(take.capture, out.labels, out.confidence, layout, subject, EVAL_SOLVE,
                                      placement=choice_name(out.placement))  # the labelling's choice, as process
    scores = {**label_scores(take, out.labels, layout, "label_"),
              **label_scores(take, labels, layout, "subject_label_")}
    return out.take.markers, assemble(take.capture, labels, layout.names).markers, scores, solved


def label_scores(take, labels, layout, prefix) -> dict:
    """Body and hand label F1 of a synthetic take's labels [T, P] against its truth."""
    from .label import metrics
    true = take.truth["point_marker"].astype(np.int64)
    vis = take.capture.visible
    m = metrics(np.where(true >= 0, true, -1)[vis], np.asarray(labels)[vis], layout)
    return {f"{prefix}{k}": m[k] for k in ("body_f1", "hand_f1")}


def calibration_errors(sub, truth, layout) -> dict:
    """Bone lengths and marker offsets of a calibration against a subject's truth (mm)."""
    e_len = np.abs(np.linalg.norm(sub.offsets, axis=1) - np.linalg.norm(truth["bone_offsets"], axis=1)) * 1000
    e_mo = np.linalg.norm(sub.marker_offsets - truth["marker_offsets"], axis=1) * 1000
    hand = np.array([p != "body" for p in layout.parts])
    return {"bone_length_mm": float(e_len[1:].mean()), "body_bone_length_mm": float(e_len[1:N_BODY].mean()),
            "hand_bone_length_mm": float(e_len[N_BODY:].mean()), "marker_offset_mm": float(e_mo.mean()),
            "body_marker_offset_mm": float(e_mo[~hand].mean()), "hand_marker_offset_mm": float(e_mo[hand].mean())}


class _Estimate:
    """The per-take estimate as a calibration (for calibration_errors)."""

    def __init__(self, res, layout, X, meas):
        self.offsets = res.skeleton.offsets
        self.marker_offsets = calibrate_marker_offsets(res, layout, np.where(meas[..., None], X, 0.0), meas,
                                                       robust=True)


def _solve_inputs(take, layout, capture):
    """(X, measured, X filled, visible) of a take's labelled ``capture`` (None: the truth's)."""
    from ...solving.gap_fill import capture_markers, fill_markers
    if capture is None:
        return filled_truth_markers(take, layout)
    X, _ = capture_markers(capture, layout)
    meas = np.isfinite(X).all(-1)
    Xf, _, _ = fill_markers(X, layout, measured=meas, max_fill_gap=EVAL_SOLVE.max_fill_gap)
    return X, meas, Xf, np.isfinite(Xf).all(-1)


def solve_ways(take, layout, model, sub, capture=None, subject_capture=None, subject_solved=None):
    """{way: (e_pos, e_rot, e_rel)} of one performance take (``capture``: its labelled
    markers, default the truth's; ``subject_capture``: the labels the subject ways solve,
    default ``capture``; ``subject_solved``: their subject solve, if done already), and the
    per-take estimate's calibration errors."""
    inputs = {False: _solve_inputs(take, layout, capture)}
    inputs[True] = inputs[False] if subject_capture is None else _solve_inputs(take, layout, subject_capture)
    X, meas = inputs[False][:2]
    truth = dict(offsets=take.truth["bone_offsets"], marker_offsets=take.truth["marker_offsets"])
    opts = {"take": {}, CALIBRATED: truth, "subject": subject_options(sub, layout),
            "subject_oracle": dict(truth, **SUBJECT_REFINEMENT)}
    out, estimate = {}, None
    for way, kw in opts.items():
        _, meas_w, Xf, vis = inputs[way.startswith("subject")]
        if way == "subject":  # the product's solve with a subject (fill, outlier passes)
            labelled = subject_capture if subject_capture is not None else capture
            r = subject_solved if subject_solved is not None else solve_capture(
                truth_capture(take, layout) if labelled is None else labelled, layout, EVAL_SOLVE, model=model,
                subject=sub)
        else:
            r = solve_markers(Xf, vis, layout, model, frame_rate=take.capture.frame_rate, measured=meas_w, **kw)
        out[way] = pose_errors(r.local_rot, r.joint_positions, take.truth)
        if way == "take":
            estimate = calibration_errors(_Estimate(r, layout, X, meas), take.truth, layout)
    return out, estimate


def session_metrics(layout, model, seed: int, subjects: int, takes: int, frames: int,
                    rom_seconds: float = ROM_SECONDS, labeller: bool = False, log=None) -> dict:
    """The keys of the module docstring over ``subjects`` sessions from ``seed``. ``model``: the
    solver each take gets (evaluation.solve.TakeSolvers, as the product chooses it), or one
    SolverModel for every take and ROM."""
    solver_of = model if callable(model) else (lambda take: model)
    errs = {w: ([], [], []) for w in WAYS}
    cal, est, secs, warnings, label_rows, per_subject = [], [], [], 0, [], []
    prefix = "chain_" if labeller else ""
    for k in range(subjects):
        s = seed + k
        subject = seed_subject(layout, s)
        rom = rom_take(layout, s, rom_seconds, subject=subject)
        t0 = time.perf_counter()
        rom_cap = labelled_capture(rom, layout, is_rom=True) if labeller else truth_capture(rom, layout)
        t1 = time.perf_counter()
        sub = calibrate(rom_cap, layout, model=solver_of(rom))
        rom_solver = getattr(model, "last", None)  # TakeSolvers: the name of the ROM's solver
        first = len(errs["subject"][0])  # this subject's takes start here
        secs.append(time.perf_counter() - t1)
        warnings += len(sub.warnings)
        cal.append(calibration_errors(sub, rom.truth, layout))
        for i in range(takes):
            take = generate_take(layout, frames, seed=s + TAKE_SEED_STEP * (i + 1), subject=subject)
            cap, checked, scores, solved = labelled_capture(take, layout, sub) if labeller else (None, None, {}, None)
            ways, estimate = solve_ways(take, layout, solver_of(take), sub, cap, checked, solved)
            label_rows.append(scores)
            est.append(estimate)
            for w, e in ways.items():
                for acc, x in zip(errs[w], e):
                    acc.append(x)
        per_subject.append(subject_row(s, rom_solver, cal[-1], errs, first))
        if log:
            row = per_subject[-1]
            log(f"  subject {s}: calibrated in {secs[-1]:.1f} s (labelling {t1 - t0:.1f} s), bones "
                f"{cal[-1]['bone_length_mm']:.2f} mm, markers {cal[-1]['marker_offset_mm']:.2f} mm, subject body "
                f"{row['subject_body_mpjpe_cm']:.3f} cm / {row['subject_body_mpjre_deg']:.2f} deg")
    out = {}
    for w in WAYS:
        summary = pose_summary(*(np.concatenate(a) for a in errs[w]))
        out.update({(f"{prefix}{k}" if w == "take" else f"{prefix}{w}_{k}"): v for k, v in summary.items()})
    for key in (label_rows[0] if label_rows and label_rows[0] else ()):  # label F1 (labeller): before / after the check
        out[f"{prefix}{key}"] = float(np.mean([r[key] for r in label_rows]))
    for name, rows in (("calibration", cal), ("take", est)):
        for key in rows[0]:
            out[f"{prefix}{name}_{key}"] = float(np.mean([r[key] for r in rows]))
    out.update({f"{prefix}calibration_s": float(np.mean(secs)), f"{prefix}calibration_s_max": float(np.max(secs)),
                f"{prefix}calibration_warnings": warnings, f"{prefix}rom_seconds": rom_seconds,
                f"{prefix}sessions": subjects, f"{prefix}session_takes": takes, f"{prefix}subjects": per_subject})
    return out


def subject_row(seed: int, solver, cal: dict, errs: dict, first: int) -> dict:
    """One session's figures (the means above are over all sessions' frames, and one hard
    subject can move them): the seed, the solver its ROM got (a placement variant's where the
    probe chose it; None for one given model), the calibration's errors, and the subject and oracle ways'
    pose errors over its takes (from index ``first`` of ``errs``)."""
    row = {"seed": seed, "solver": solver, "bone_length_mm": round(cal["bone_length_mm"], 3),
           "marker_offset_mm": round(cal["marker_offset_mm"], 3)}
    for way in ("subject", "subject_oracle"):
        summary = pose_summary(*(np.concatenate(a[first:]) for a in errs[way]))
        row.update({f"{way}_{k}": round(v, 4) for k, v in summary.items() if "relative" not in k})
    return row


def real_subject_metrics(paths, layout_name, model_dir=None, labeller=False) -> list:
    """Per real labelled take: calibrated from its first REAL_CALIBRATION_S seconds, then solved
    whole with that subject, beside today's per-take solve (marker residual, flip frames).
    ``labeller``: also the whole take labelled blind (labels stripped, points shuffled, as
    ``eval label --c3d``) and its body label F1 before / after the subject check."""
    from ...io.c3d_io import read_c3d
    from ...solving.solve import solve_capture
    from .solve import _real_summary
    rows = []
    for path in paths:
        cap = read_c3d(path)
        n = min(cap.n_frames, int(round(REAL_CALIBRATION_S * cap.frame_rate)))
        first = Capture(positions=cap.positions[:n], labels=cap.labels, frame_rate=cap.frame_rate)
        sub = calibrate(first, layout_name, model_dir=model_dir, source=os.path.basename(path))
        today = _real_summary(solve_capture(cap, layout_name, EVAL_SOLVE, model_dir=model_dir), layout_name)
        subj = _real_summary(solve_capture(cap, layout_name, EVAL_SOLVE, model_dir=model_dir, subject=sub), layout_name)
        rows.append({"take": os.path.basename(path), "frames": cap.n_frames, "calibration_frames": n,
                     "calibration_s": sub.source["seconds"], "warnings": len(sub.warnings),
                     "marker_residual_cm": round(today["marker_residual_cm"], 3),
                     "subject_marker_residual_cm": round(subj["marker_residual_cm"], 3),
                     "flip_frames": today["flip_frames"], "subject_flip_frames": subj["flip_frames"]})
        if labeller:
            rows[-1].update(_real_check_row(path, layout_name, sub, model_dir))
    return rows


def _real_check_row(path, layout_name, sub, model_dir) -> dict:
    """Body label F1 of a real take labelled blind, before / after the subject check (strict;
    duplicates as one where the file has them) and how many samples the check changed."""
    from ...body.layouts import load_layout
    from ...labelling.networks import label_capture
    from ...pipeline import final_labels
    from .label import c3d_case, score
    layout = load_layout(layout_name)
    case, _ = c3d_case(path, layout, 0)
    result = label_capture(case.capture, layout, model_dir=model_dir)
    plain, _, _, _ = final_labels(case.capture, result, layout, DEFAULT_NULL_THRESHOLD)
    checked, _, _, changed = final_labels(case.capture, result, layout, DEFAULT_NULL_THRESHOLD, sub)
    row = {"subject_relabelled": changed}
    for key, labels in (("label", plain), ("subject_label", checked)):
        sc = score([case], [labels], layout)
        row[f"{key}_body_f1"] = round(sc["body_f1"], 3)
        if "coincident_as_one" in sc:
            row[f"{key}_body_f1_as_one"] = round(sc["coincident_as_one"]["body_f1"], 3)
    return row
