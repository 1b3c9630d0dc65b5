"""Labelling, solving and baking speed on a generated production take.

Baselines in the same run: per-frame labelling against labelling through
tracklets; the optimisation solver (baseline_solve) against the hybrid
solver; the solve with the refinement's dense steps (dense_refinement, before
issue 21) against today's tree steps; a keyframe_insert bake of a few bones
against the bulk bake.

How the networks run (onnx_sessions.RunConfig) is timed against today's path
(onnx_sessions.TODAY, the code before issue 21) in the same run: labelling and
solving under both, alternating, ``--repeats`` times each (the best of each
kept, so a busy moment of the machine counts against neither), and each lever
alone on per-frame labelling (``label_per_frame_<lever>_fps``). Every
``*_speedup`` row is the default's rate over today's. Today's path and the
``logsumexp_graphs`` lever run the labelling networks as exported before their
Sinkhorn became log-softmaxes (graph_baseline: the same weights, from git); the
``astype_store``, ``sorted_medians``, ``nanmedian_centres``, ``every_pair_medians``,
``lockstep_chunks``, ``serial_probes`` and ``one_piece_rigid_check`` rows put back the code
before a lever of the labelling stage (label_baselines), each alone; the
``keyed_alignment`` rows run the alignment on 40 key frames a second (OPTIONS: an option,
not the default, since it moves the labels a little, README).
"""

import time
from contextlib import ExitStack, contextmanager
from dataclasses import replace

import numpy as np

from ...onnx_sessions import TODAY, RunConfig, current, session, using
from .graph_baseline import BEFORE, previous_graphs
from .label_baselines import CODE_LEVERS, LOOP_LEVERS

# options of the labelling that are not its defaults, each its own row (issue 21): the
# alignment on 40 key frames a second (labelling.keyed_alignment; moves the labels a little)
OPTIONS = {"keyed_alignment": {"align_key_hz": 40.0}}
# each lever alone, as its own row beside today's path (issue 21)
LEVERS = {
    "onnx_1thread": RunConfig(threads=1, spinning=True, batch=0, workers=1),
    "onnx_1thread_64": RunConfig(threads=1, spinning=True, batch=64, workers=1),
    "onnx_2threads_nospin": RunConfig(threads=2, spinning=False, batch=0, workers=1),
    "onnx_2workers_64": RunConfig(threads=1, spinning=False, batch=64, workers=2),
}


def best_times(jobs: dict, repeats: int) -> dict:
    """Seconds of each job (name -> callable), the best of ``repeats`` runs, the jobs run
    in turn and in reverse order every other round (load drifts hit all of them alike)."""
    names = list(jobs)
    best = {k: float("inf") for k in names}
    for r in range(max(1, repeats)):
        for k in (names if r % 2 == 0 else names[::-1]):
            t = time.perf_counter()
            jobs[k]()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def warm(configs, layout) -> None:
    """Every network of the take opened under each configuration before anything is timed."""
    from ...labelling.networks import model_paths, stages
    from ...solving.solve import model_path
    paths = [model_paths(layout.name, s)[0] for s in stages(layout)] + [model_path(layout.name)[0]]
    for c in configs:
        for p in paths:
            session(p, c)


def under(config, fn, *a, **kw):
    """A job running fn(*a, **kw) with the networks run as ``config``."""
    def job():
        with using(config):
            return fn(*a, **kw)
    return job


def _take(args):
    from ...synth.takes import generate_take
    frames = int(getattr(args, "pipeline_frames", 2400))
    return generate_take("production", n_frames=frames, seed=5, noise="production")


def versus_today(report, stage, frames, repeats, config, fn, *a, levers=None, today=TODAY, code_levers=None,
                 options=None, **kw):
    """Rows ``<stage>_fps`` (fn(*a, **kw) with the networks run as ``config``),
    ``<stage>_today_fps`` (as ``today``), ``<stage>_speedup`` and ``<stage>_<lever>_fps`` for
    each of ``levers`` (RunConfigs), of ``code_levers`` (name -> a context manager putting
    back the code before that lever, run as ``config``) and of ``options`` (name -> keyword
    arguments of fn that are not its defaults, run as ``config``), all timed in turn (best_times)."""
    jobs = {"today": under(today, fn, *a, **kw), "default": under(config, fn, *a, **kw)}
    jobs.update({k: under(c, fn, *a, **kw) for k, c in (levers or {}).items()})
    jobs.update({k: under(config, fn, *a, **{**kw, **o}) for k, o in (options or {}).items()})
    for k, patch in (code_levers or {}).items():
        jobs[k] = patched(patch, under(config, fn, *a, **kw))
    if code_levers:  # today's path is the code before them too
        jobs["today"] = patched(lambda: _all(code_levers.values()), jobs["today"])
    s = best_times(jobs, repeats)
    report[f"{stage}_fps"], report[f"{stage}_today_fps"] = frames / s.pop("default"), frames / s.pop("today")
    report[f"{stage}_speedup"] = report[f"{stage}_fps"] / report[f"{stage}_today_fps"]
    report.update({f"{stage}_{k}_fps": frames / v for k, v in s.items()})


def patched(patch, job):
    """``job`` run inside the context manager ``patch()`` makes."""
    def run_patched():
        with patch():
            return job()
    return run_patched


@contextmanager
def _all(patches):
    with ExitStack() as stack:
        for p in patches:
            stack.enter_context(p())
        yield


def refinement_versus_dense(report, frames, repeats, fn, *a):
    """Rows ``solve_dense_refinement_fps`` (the solve with the refinement's steps taken the
    dense way, the path before issue 21) and ``solve_refinement_speedup`` (the tree step's
    solve over it), timed in turn with the default solve (best_times)."""
    from .dense_refinement import dense_refinement

    def dense():
        with dense_refinement():
            fn(*a)
    s = best_times({"tree": lambda: fn(*a), "dense": dense}, repeats)
    report["solve_tree_refinement_fps"] = frames / s["tree"]
    report["solve_dense_refinement_fps"] = frames / s["dense"]
    report["solve_refinement_speedup"] = s["dense"] / s["tree"]


def run(report: dict, args) -> None:
    from ...labelling.labelled_take import assemble
    from ...labelling.networks import label_capture
    from ...body.layouts import load_layout
    from ..evaluation.solve import EVAL_SOLVE
    from ...solving.solve import solve_capture

    layout = load_layout("production")
    take = _take(args)
    raw = take.capture
    T = raw.n_frames
    report["pipeline_take"] = f"{T} frames, {raw.n_points} raw columns, production layout"

    repeats = int(getattr(args, "repeats", 2))
    default = current()
    before = previous_graphs()  # today's path ran the logsumexp graphs: so does its row
    today = replace(TODAY, model_dir=before)
    levers = dict(LEVERS)
    if before is None:
        report["label_graph_baseline"] = f"unavailable: no git history of {BEFORE} (today's rows use the shipped graphs)"
    else:
        levers["logsumexp_graphs"] = replace(default, model_dir=before)
    warm([today, default, *levers.values()], layout)
    versus_today(report, "label_per_frame", T, repeats, default, label_capture, raw, layout, per_frame=True,
                 levers=levers, today=today, code_levers=LOOP_LEVERS,
                 options=OPTIONS)
    versus_today(report, "label", T, repeats, default, label_capture, raw, layout, per_frame=False, today=today,
                 code_levers=CODE_LEVERS, options=OPTIONS)
    result = label_capture(raw, layout, per_frame=False)

    markers = assemble(raw, result.labels, layout.names, result.confidence).markers
    solved = solve_capture(markers, layout, EVAL_SOLVE)
    versus_today(report, "solve", T, repeats, default, solve_capture, markers, layout, EVAL_SOLVE)
    refinement_versus_dense(report, T, repeats, solve_capture, markers, layout, EVAL_SOLVE)
    from ...solving.baseline import fit_take
    n = min(T, 240)  # the optimiser is slow: a slice, reported per frame
    X = solved.markers[:n]
    t = time.perf_counter()
    fit_take(X, np.isfinite(X).all(-1), layout, solved.skeleton)
    report["solve_baseline_fps"] = n / (time.perf_counter() - t)

    bake(report, solved)


def bake(report, solved, naive_bones: int = 3, frames_total: int = 36000):
    from ..blender_session import addon_module, empty_scene
    from ...body.rig import pose_channels, rig_from_skeleton

    armature = addon_module("operators.armature")
    markers = addon_module("operators.markers")
    empty_scene()
    bones = rig_from_skeleton(solved.skeleton)
    loc, quats = pose_channels(bones, solved.root_translation, solved.local_rot)
    # A 5-minute take: the solved motion repeated (bake cost depends on the key count only).
    reps = int(np.ceil(frames_total / len(loc)))
    loc, quats = np.tile(loc, (reps, 1))[:frames_total], np.tile(quats, (reps, 1, 1))[:frames_total]
    frames = np.arange(1, frames_total + 1, dtype=np.float32)
    coll = markers.ensure_collection("bench")
    obj = armature.build_armature("bench", bones, coll)
    t = time.perf_counter()
    armature.bake_pose(obj, bones, frames, loc, quats)
    report["bake_s"] = time.perf_counter() - t
    report["bake_take"] = f"{frames_total} frames x {len(bones)} bones"
    report["bake_keys"] = int(len(frames) * (3 + 4 * len(bones)))
    # Baseline: keyframe_insert per bone and frame, on a few bones and the first
    # 2400 frames (its cost grows faster than linearly), scaled linearly: a lower bound.
    naive = armature.build_armature("naive", bones, coll)
    n = min(len(frames), 2400)
    t = time.perf_counter()
    for j in range(naive_bones):
        pb = naive.pose.bones[bones[j].name]
        for i, f in enumerate(frames[:n]):
            pb.rotation_quaternion = quats[i, j]
            pb.keyframe_insert("rotation_quaternion", frame=float(f))
    naive_s = (time.perf_counter() - t) * len(bones) / naive_bones * len(frames) / n
    report["bake_naive_s"] = naive_s
    report["bake_naive_ratio"] = naive_s / report["bake_s"]
    empty_scene()
