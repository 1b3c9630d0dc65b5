"""Tracklet clustering speed and memory on a long synthetic take, and the
synthetic marker take it (and tests/test_tracklets.py) runs on.

The take stands in for a labelling network's output: body-like marker clouds
(a moving, turning torso and two swinging hands of densely spaced markers),
occlusion gaps, ghosts that persist a few frames, slots shuffled every frame,
features that are noisy per-label embeddings and confidences whose per-frame
argmax is wrong at a given rate.
"""

import resource
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class MarkerTake:
    positions: np.ndarray  # float32 [T, P, 3], NaN absent
    features: Optional[np.ndarray]  # float32 [T, P, F]
    confidences: Optional[np.ndarray]  # float32 [T, P, N+1], last = null
    truth: np.ndarray  # int32 [T, P]: label 0..N-1, -1 ghost or absent
    frame_rate: float


def _spaced_points(rng, n, radii, min_dist):
    """n points in an axis-aligned ellipsoid, at least min_dist apart (rejection sampling)."""
    pts = []
    while len(pts) < n:
        p = rng.uniform(-1, 1, 3)
        if (p ** 2).sum() > 1:
            continue
        p = p * radii
        if all(np.linalg.norm(p - q) >= min_dist for q in pts):
            pts.append(p)
    return np.array(pts)


def _sines(rng, t, count, freq, amp):
    """Sum of random sinusoids: a smooth signal, float64 [len(t)]."""
    f = rng.uniform(*freq, count)
    a = rng.uniform(*amp, count)
    ph = rng.uniform(0, 2 * np.pi, count)
    return (a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(axis=0)


def label_confidences(truth: np.ndarray, n_labels: int, error_rate: float,
                      rng: np.random.Generator, dtype=np.float32) -> np.ndarray:
    """Softmax confidences [T, P, N+1] (``dtype``) for true labels ``truth`` (-1 = null).

    The true label gets a strong logit; with probability ``error_rate`` a random
    label (null included) gets a stronger one, so the per-frame argmax is wrong.
    """
    L = n_labels + 1
    out = np.empty(truth.shape + (L,), dtype)
    for t0 in range(0, truth.shape[0], 2048):
        tr = truth[t0:t0 + 2048]
        target = np.where(tr < 0, n_labels, tr)
        logit = rng.normal(0, 1.0, tr.shape + (L,)).astype(np.float32)
        wrong = rng.random(tr.shape) < error_rate
        bump = np.where(wrong, rng.integers(0, L, tr.shape), target)
        np.put_along_axis(logit, target[..., None], 5.0, axis=2)
        np.put_along_axis(logit, bump[..., None],
                          np.where(wrong, 6.0, 5.0)[..., None].astype(np.float32), axis=2)
        logit -= logit.max(axis=2, keepdims=True)
        np.exp(logit, out=logit)
        logit /= logit.sum(axis=2, keepdims=True)
        out[t0:t0 + 2048] = logit
    return out


def marker_take(frames: int = 600, markers: int = 60, frame_rate: float = 120.0, seed: int = 0,
                ghosts: float = 1.0, gaps_per_s: float = 0.05, error_rate: float = 0.15,
                feature_dim: Optional[int] = 16, feature_noise: float = 0.3,
                with_confidences: bool = True, jitter: float = 0.0005,
                feature_dtype=np.float32) -> MarkerTake:
    """A synthetic take of ``markers`` labelled markers plus ghosts.

    ghosts: mean ghost points per frame; gaps_per_s: occlusions per marker per
    second (half 1-3 frames, half 10-60 frames); error_rate: fraction of
    samples whose confidences favour a wrong label.
    """
    rng = np.random.default_rng(seed)
    T, N = frames, markers
    t = np.arange(T) / frame_rate
    n_hand = 2 * max(1, int(round(N * 0.2)))
    n_body = N - n_hand
    root = np.stack([_sines(rng, t, 3, (0.03, 0.15), (0.3, 1.2)),
                     _sines(rng, t, 3, (0.03, 0.15), (0.3, 1.2)), np.zeros(T)], axis=1)
    heading = _sines(rng, t, 2, (0.05, 0.3), (0.5, 1.5))
    c, s = np.cos(heading), np.sin(heading)

    def rotate(off):  # off [..., 3] in the body frame -> world offsets [T, ..., 3]
        x, y, z = off[..., 0], off[..., 1], off[..., 2]
        cx = c.reshape((T,) + (1,) * x.ndim)
        sx = s.reshape((T,) + (1,) * x.ndim)
        return np.stack([cx * x - sx * y, sx * x + cx * y, np.broadcast_to(z, cx.shape[:1] + z.shape)],
                        axis=-1)

    pos = np.empty((T, N, 3), np.float32)
    body = _spaced_points(rng, n_body, np.array([0.25, 0.18, 0.85]), 0.05) + [0, 0, 1.0]
    pos[:, :n_body] = root[:, None] + rotate(body)
    for h, side in enumerate((-1.0, 1.0)):
        swing = np.stack([_sines(rng, t, 2, (0.3, 1.2), (0.03, 0.12)) for _ in range(3)], axis=1)
        centre = root + rotate(np.array([0.0, side * 0.55, 1.0])) + swing  # never inside the torso
        hand = _spaced_points(rng, n_hand // 2, np.array([0.06, 0.05, 0.04]), 0.015)
        cols = slice(n_body + h * (n_hand // 2), n_body + (h + 1) * (n_hand // 2))
        pos[:, cols] = centre[:, None] + rotate(hand)
    pos += rng.normal(0, jitter, pos.shape).astype(np.float32)

    # Occlusions.
    n_gaps = rng.poisson(gaps_per_s * T / frame_rate * N)
    g_m = rng.integers(0, N, n_gaps)
    g_t = rng.integers(0, T, n_gaps)
    g_len = np.where(rng.random(n_gaps) < 0.5, rng.integers(1, 4, n_gaps), rng.integers(10, 61, n_gaps))
    for m, t0, ln in zip(g_m, g_t, g_len):
        pos[t0:t0 + ln, m] = np.nan

    # Ghosts: slots that switch on for 1-20 frames at a point near the body.
    G = max(1, int(np.ceil(ghosts * 3))) if ghosts > 0 else 0
    gpos = np.full((T, G, 3), np.nan, np.float32)
    gfeat_id = np.zeros((T, G), np.int64)
    if G:
        per_slot = ghosts / G
        n_events = rng.poisson(per_slot * T / 10.5 * G)
        e_slot = rng.integers(0, G, n_events)
        e_t = rng.integers(0, T, n_events)
        e_len = rng.integers(1, 21, n_events)
        for k, (g, t0, ln) in enumerate(zip(e_slot, e_t, e_len)):
            t1 = min(T, t0 + ln)
            gpos[t0:t1, g] = root[t0] + rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 1.9])
            gfeat_id[t0:t1, g] = k
        gpos += rng.normal(0, jitter, gpos.shape).astype(np.float32)

    P = N + G
    perm = np.argsort(rng.random((T, P)), axis=1)  # slot p of frame t holds source perm[t, p]
    allpos = np.concatenate([pos, gpos], axis=1)
    positions = np.take_along_axis(allpos, perm[..., None], axis=1)
    visible = ~np.isnan(positions[..., 0])
    truth = np.where((perm < N) & visible, perm, -1).astype(np.int32)
    del allpos, pos, gpos

    features = None
    if feature_dim:
        emb = rng.normal(0, 1, (N, feature_dim)).astype(np.float32)
        emb /= np.linalg.norm(emb, axis=1, keepdims=True)
        features = np.empty((T, P, feature_dim), feature_dtype)
        ghost_rng = np.random.default_rng(seed + 1)
        n_ghost_emb = int(gfeat_id.max()) + 1 if G else 1
        gemb = ghost_rng.normal(0, 1, (n_ghost_emb, feature_dim)).astype(np.float32)
        gemb /= np.linalg.norm(gemb, axis=1, keepdims=True)
        for t0 in range(0, T, 4096):
            sl = slice(t0, t0 + 4096)
            src = perm[sl]
            gid = np.take_along_axis(np.concatenate([np.zeros_like(src[:, :N]), gfeat_id[sl]], axis=1),
                                     src, axis=1)
            f = np.where((src < N)[..., None], emb[np.minimum(src, N - 1)], gemb[gid])
            f += rng.normal(0, feature_noise / np.sqrt(feature_dim), f.shape).astype(np.float32)
            features[sl] = f

    confidences = label_confidences(truth, N, error_rate, rng) if with_confidences else None
    if confidences is not None:
        confidences[~visible] = np.nan
    return MarkerTake(positions, features, confidences, truth, float(frame_rate))


def _maxrss_mb() -> float:
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def _status_mb(field: str) -> Optional[float]:
    """VmRSS / VmHWM (MB) from /proc/self/status; None where there is none (not Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return None


class StagePeak:
    """The peak resident memory of a block of code: the process's peak is reset to its
    resident size on entry (Linux: /proc/self/clear_refs), so ``peak_mb`` is the most the
    process held inside the block (its inputs included) and ``extra_mb`` what the block
    added to what it started with. Both None where the peak cannot be reset."""

    def __enter__(self):
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            self.start_mb = _status_mb("VmRSS")
        except OSError:
            self.start_mb = None
        return self

    def __exit__(self, *exc):
        peak = _status_mb("VmHWM") if self.start_mb is not None else None
        self.peak_mb = peak
        self.extra_mb = None if peak is None else round(peak - self.start_mb, 1)
        return False


def clustering(take, conf, params):
    """(seconds, StagePeak, Tracklets) of the clustering as the pipeline runs it: nodes, the
    motion pass's per-frame labels from the confidences, the tracklet graph and its chains."""
    from ...tracking.graph import flatten_nodes
    from ...tracking.tracklets import build_tracklets, per_frame_labels
    with StagePeak() as peak:
        t = time.perf_counter()
        nodes = flatten_nodes(take.positions)
        labels = None
        if conf is not None and params.motion:  # the motion pass's velocities come from the labels
            labels = per_frame_labels(take.positions, conf.reshape(-1, conf.shape[2]), nodes=nodes)
        trk = build_tracklets(take.positions, take.features, take.frame_rate, params, labels, nodes)
        seconds = time.perf_counter() - t
    return seconds, peak, trk


def _stored(conf: np.ndarray, store: str):
    """The confidences as the pipeline keeps them ("top": TopScores) or as they are ("dense")."""
    from ...labelling.top_scores import TopScores
    return TopScores.from_dense(conf) if store == "top" else conf


def bench_tracklets(frames: int = 72000, points: int = 90, seed: int = 0,
                    with_labels: bool = True, feature_dim: int = 64, params=None,
                    conf_dtype=np.float16, conf_store: str = "top") -> dict:
    """Seconds and memory to cluster (and label) a synthetic take of
    ``frames`` x ``points`` (default: 10 minutes at 120 Hz, 90 markers plus ghosts).

    Features have the labelling networks' width (64). tracklet_s: clustering
    (graph + greedy K-partite); label_s: the labelling after it (splits, L-q
    scores, conflicts) on generated confidences, stored as ``conf_dtype``:
    float16 by default, since float32 confidences of a 10-minute take are 2.4 GB
    on their own, and kept as label_capture keeps them (``conf_store`` "top": each point's
    most probable labels, labelling.top_scores; "dense": every label's). They exist before the clustering, as in the pipeline: with
    ``params.motion`` their argmax labels give the velocities (in tracklet_s). *_cpu_s: the
    same in process CPU time (both threads counted). stage_peak_mb: the process's peak
    resident memory during the clustering, its inputs included; stage_extra_mb: what the
    clustering added to them (``StagePeak``). cluster_peak_mb / peak_mb: the process's peak
    (ru_maxrss) after clustering / at the end, the inputs' generation included, so upper
    bounds. Timed without tracemalloc, which slows numpy-heavy code ~1.5x.
    """
    from ...tracking.tracklets import TrackletParams, label_tracklets

    params = params or TrackletParams()
    # features float16, as label_capture stores a take's
    take = marker_take(frames, points, seed=seed, feature_dim=feature_dim, with_confidences=False,
                       feature_dtype=np.float16)
    inputs = take.positions.nbytes + take.features.nbytes
    conf = None
    if with_labels:  # the confidences exist before clustering, as in the pipeline
        conf = _stored(label_confidences(take.truth, points, 0.15, np.random.default_rng(seed), conf_dtype),
                       conf_store)
        inputs += conf.nbytes
    c0 = time.process_time()
    seconds, peak, trk = clustering(take, conf if params.motion else None, params)
    c1 = time.process_time()
    out = {"frames": frames, "points": points, "samples": int(len(trk.nodes)),
           "tracklets": int(trk.count), "tracklet_s": round(seconds, 3),
           "tracklet_cpu_s": round(c1 - c0, 3), "stage_peak_mb": peak.peak_mb,
           "stage_extra_mb": peak.extra_mb, "cluster_peak_mb": _maxrss_mb(), "motion": params.motion}
    if with_labels:
        t1, c1 = time.perf_counter(), time.process_time()
        labels, _, _ = label_tracklets(take.positions, take.features, conf, take.frame_rate,
                                       params, tracklets=trk)
        out["label_s"] = round(time.perf_counter() - t1, 3)
        out["label_cpu_s"] = round(time.process_time() - c1, 3)
        real = take.truth >= 0
        out["label_accuracy"] = round(float((labels[real] == take.truth[real]).mean()), 5)
    out["input_mb"] = round(inputs / 2 ** 20, 1)
    out["peak_mb"] = _maxrss_mb()
    return out


def run(report: dict, args) -> None:
    """bench stage: a 10-minute 120 Hz take with 90 points per frame, clustered and labelled;
    then its clustering by today's path and by the path before (``tracklet_baseline``),
    alternating, ``--repeats`` times each (the best of each kept, with its memory)."""
    from ...tracking.tracklets import TrackletParams
    from .tracklet_baseline import previous_tracklets
    frames = int(getattr(args, "tracklet_frames", 72000))
    out = bench_tracklets(frames=frames, points=90)
    report["tracklet_take"] = f"{out['frames']} frames x {out['points']} points"
    for key in ("tracklet_cpu_s", "label_s", "label_accuracy", "cluster_peak_mb", "input_mb"):
        if key in out:
            report[key if key.startswith("tracklet") else f"tracklet_{key}"] = out[key]
    take = marker_take(frames, 90, seed=0, feature_dim=64, with_confidences=False, feature_dtype=np.float16)
    conf = _stored(label_confidences(take.truth, 90, 0.15, np.random.default_rng(0), np.float16), "top")
    params = TrackletParams()
    best = {"today": (out["tracklet_s"], out["stage_peak_mb"], out["stage_extra_mb"])}
    for r in range(max(1, int(getattr(args, "repeats", 2)))):
        for path in (("before", "today") if r % 2 == 0 else ("today", "before")):
            if path == "before":
                with previous_tracklets():
                    seconds, peak, _ = clustering(take, conf, params)
            else:
                seconds, peak, _ = clustering(take, conf, params)
            if path not in best or seconds < best[path][0]:
                best[path] = (round(seconds, 3), peak.peak_mb, peak.extra_mb)
    for path, name in (("today", "tracklet"), ("before", "tracklet_before")):
        report[f"{name}_s"], report[f"{name}_stage_peak_mb"], report[f"{name}_stage_extra_mb"] = best[path]
    report["tracklet_speedup"] = round(best["before"][0] / max(best["today"][0], 1e-9), 2)
    alone = _in_own_process(frames)
    if alone is not None:  # the stage's peak with its inputs, nothing else in the process
        report["tracklet_alone_s"], report["tracklet_alone_stage_peak_mb"] = alone["tracklet_s"], alone["stage_peak_mb"]


def _in_own_process(frames: int):
    """bench_tracklets of a take of ``frames`` x 90 in a fresh Python (this module's main):
    what the bench's process held before does not count in its peak. None if it fails."""
    import json
    import subprocess
    import sys
    from ...constants import REPO_ROOT
    run = subprocess.run([sys.executable, "-m", "romo_blender.dev.benchmarks.tracklets", str(frames), "90"],
                         cwd=REPO_ROOT, capture_output=True, text=True)
    try:
        return json.loads(run.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return None


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(bench_tracklets(*(int(a) for a in sys.argv[1:]))))
