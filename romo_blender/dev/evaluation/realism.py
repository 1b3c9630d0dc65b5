"""``eval synth``: how closely generated captures match a real labelled one.

Generated takes (random subjects, procedural motion, or BVH-driven with ``--bvh``) are
posed with the real take's layout and compared with the real markers on:

* per-marker speed and acceleration distributions,
* inter-marker distances of rigid pairs (two markers on one segment) and of pairs across
  one joint (markers on a segment and its parent),
* pose-space coverage: marker-only joint angles (knees, elbows, hips, shoulder elevation,
  trunk tilt) and the pelvis height relative to the head.

The overlap measure is histogram intersection (HI = sum of min(p, q) over shared bins of
the two normalised histograms; 1 = identical, 0 = disjoint). ``coverage`` is the fraction
of the real pose histogram's mass that falls in bins the generated data also reaches.
PNG plots go to ``--plots`` (matplotlib, a dev dependency, imported only here).
"""

import os

import numpy as np

from ...body.layouts import load_layout
from ...body.skeleton import PARENTS
from ...errors import RomoError
from ...io.c3d_io import read_c3d

HELP = "compare generated captures with a real labelled take (speed, acceleration, distances, poses)"
DEFAULT_C3D = os.path.join("..", "shared", "data", "c3d", "real", "cmu_85_02.c3d")

# angle features: (name, a, b, c) = angle at b between b->a and b->c, per side where L/R
_ANGLES = [("knee", "{s}FWT", "{s}KNE", "{s}ANK"), ("elbow", "{s}SHO", "{s}ELB", "{s}WRA"),
           ("hip", "{s}SHO", "{s}FWT", "{s}KNE")]
_BINS = {"speed": (0, 6, 60), "accel": (0, 80, 60), "rigid": (0, 0.5, 50), "cross": (0, 1.0, 50),
         "angle": (0, 180, 36), "ratio": (-0.2, 1.2, 35), "tilt": (0, 180, 36)}


def add_arguments(p):
    p.add_argument("--c3d", nargs="+", default=[DEFAULT_C3D],
                   help="real labelled take(s), pooled (default: CMU 85_02)")
    p.add_argument("--layout", default="cmu41", help="layout of the real take (default cmu41)")
    p.add_argument("--takes", type=int, default=10, help="generated takes (default 10)")
    p.add_argument("--frames", type=int, default=1200, help="frames per generated take")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bvh", nargs="*", default=[], help="also drive generated takes with these BVH files")
    p.add_argument("--plots", default=os.path.join("out", "eval_synth"),
                   help="folder for the PNG histograms (default out/eval_synth; '' = none)")


def hist(x, kind):
    lo, hi, n = _BINS[kind]
    h, _ = np.histogram(np.clip(x[np.isfinite(x)], lo, hi - 1e-9), bins=n, range=(lo, hi))
    return h / max(h.sum(), 1)


def intersection(a, b, kind) -> float:
    return float(np.minimum(hist(a, kind), hist(b, kind)).sum())


def coverage(real, gen, kind) -> float:
    hr, hg = hist(real, kind), hist(gen, kind)
    return float(hr[hg > 0].sum())


def _angle(p, a, b, c):
    u, v = p[:, a] - p[:, b], p[:, c] - p[:, b]
    cos = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1) + 1e-9)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def features(markers, rate, layout):
    """dict name -> (kind, values) for one labelled take [T, M, 3]."""
    idx = {n: i for i, n in enumerate(layout.names)}
    out = {}
    vel = np.diff(markers, axis=0) * rate
    out["speed"] = ("speed", np.linalg.norm(vel, axis=-1).ravel())
    out["accel"] = ("accel", np.linalg.norm(np.diff(vel, axis=0) * rate, axis=-1).ravel())
    rigid, cross = [], []
    J = layout.joints
    for a in range(layout.n_markers):
        for b in range(a + 1, layout.n_markers):
            d = np.linalg.norm(markers[:, a] - markers[:, b], axis=-1)
            if J[a] == J[b]:
                rigid.append(d)
            elif PARENTS[J[a]] == J[b] or PARENTS[J[b]] == J[a]:
                cross.append(d)
    out["rigid_dist"] = ("rigid", np.concatenate(rigid) if rigid else np.zeros(0))
    out["cross_joint_dist"] = ("cross", np.concatenate(cross) if cross else np.zeros(0))
    for name, *tri in _ANGLES:
        vals = [_angle(markers, *[idx[t.format(s=s)] for t in tri]) for s in "LR"
                if all(t.format(s=s) in idx for t in tri)]
        if vals:
            out[f"{name}_angle"] = ("angle", np.concatenate(vals))
    if all(k in idx for k in ("LSHO", "LELB", "RSHO", "RELB")):
        down = np.array([0, 0, -1.0])
        vals = []
        for s in "LR":
            u = markers[:, idx[s + "ELB"]] - markers[:, idx[s + "SHO"]]
            vals.append(np.degrees(np.arccos(np.clip(u @ down / (np.linalg.norm(u, axis=-1) + 1e-9), -1, 1))))
        out["arm_elevation"] = ("angle", np.concatenate(vals))
    pel = [idx[k] for k in ("LFWT", "RFWT", "LBWT", "RBWT") if k in idx]
    if pel and "C7" in idx:
        mid = markers[:, pel].mean(1)
        u = markers[:, idx["C7"]] - mid
        out["trunk_tilt"] = ("tilt", np.degrees(np.arccos(np.clip(u[:, 2] / (np.linalg.norm(u, axis=-1) + 1e-9), -1, 1))))
        head = [idx[k] for k in ("LFHD", "RFHD", "LBHD", "RBHD") if k in idx]
        if head:
            top = markers[:, head].mean(1)[:, 2]
            out["pelvis_height_ratio"] = ("ratio", mid[:, 2] / np.maximum(np.percentile(top, 95), 0.5))
    return out


def _real_markers(path, layout):
    cap = read_c3d(path)
    cols = []
    for n in layout.names:
        if n not in cap.labels:
            raise RomoError(f"real take has no marker {n!r} of layout {layout.name!r}", path)
        cols.append(cap.labels.index(n))
    return cap.positions[:, cols].astype(np.float64), cap.frame_rate


# Cleaned real takes keep very little measurement noise (CMU 85_02: its acceleration near
# rest allows no more than a few hundredths of a mm); the generated markers get that much.
MEASUREMENT_SD = 0.00002


def _noise():
    from ...synth.takes import noise_config
    cfg = noise_config("clean")
    cfg.name = "eval"
    return cfg


def _measured(take, rng):
    m = take.truth["markers"].astype(np.float64)
    return m + rng.normal(0, MEASUREMENT_SD, m.shape)


def generated_markers(layout, n_takes, frames, seed, bvh_files=()):
    from ...body.subject import sample_subject
    from ...synth.takes import generate_take
    takes = []
    rng = np.random.default_rng(seed)
    for k in range(n_takes):
        tk = generate_take(layout, frames, seed=int(rng.integers(1 << 31)), noise=_noise(), hands=False)
        takes.append((_measured(tk, rng), float(tk.truth["rate"])))
    for path in bvh_files:
        from ...synth.bvh_motion import load_bvh, retarget
        sub = sample_subject(layout, rng)
        m = retarget(load_bvh(path), sub.skeleton, rng=rng)
        tk = generate_take(layout, m.n_frames, seed=int(rng.integers(1 << 31)), noise=_noise(), motion=m,
                           subject=sub, rate=m.rate)
        takes.append((_measured(tk, rng), m.rate))
    return takes


def rigid_pair_error(real, gen_takes, layout) -> float:
    """Median over rigid pairs of |generated median distance / real median distance - 1|."""
    errs = []
    for a in range(layout.n_markers):
        for b in range(a + 1, layout.n_markers):
            if layout.joints[a] == layout.joints[b]:
                r = np.nanmedian(np.linalg.norm(real[:, a] - real[:, b], axis=-1))
                g = np.median(np.concatenate([np.linalg.norm(m[:, a] - m[:, b], axis=-1) for m, _ in gen_takes]))
                errs.append(abs(g / r - 1))
    return float(np.median(errs)) if errs else float("nan")


def compare(real_feats, gen_feats):
    metrics = {}
    for name, (kind, r) in real_feats.items():
        g = gen_feats[name][1]
        metrics[f"HI_{name}"] = intersection(r, g, kind)
        if kind in ("angle", "tilt", "ratio"):
            metrics[f"coverage_{name}"] = coverage(r, g, kind)
    his = [v for k, v in metrics.items() if k.startswith("HI_")]
    metrics["HI_mean"] = float(np.mean(his))
    return metrics


def _merge(feat_list):
    out = {}
    for f in feat_list:
        for k, (kind, v) in f.items():
            out.setdefault(k, (kind, []))[1].append(v)
    return {k: (kind, np.concatenate(v)) for k, (kind, v) in out.items()}


def plot(real_feats, gen_feats, metrics, folder):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(folder, exist_ok=True)
    names = list(real_feats)
    cols = 4
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows))
    for ax, name in zip(np.ravel(axes), names):
        kind, r = real_feats[name]
        lo, hi, n = _BINS[kind]
        edges = np.linspace(lo, hi, n + 1)
        ax.stairs(hist(r, kind), edges, label="real", color="k", linewidth=1.5)
        ax.stairs(hist(gen_feats[name][1], kind), edges, label="generated", color="tab:orange", fill=True, alpha=0.5)
        ax.set_title(f"{name}  HI={metrics['HI_' + name]:.2f}", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in np.ravel(axes)[len(names):]:
        ax.axis("off")
    np.ravel(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    path = os.path.join(folder, "synth_realism.png")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run(args) -> dict:
    layout = load_layout(args.layout)
    paths = [args.c3d] if isinstance(args.c3d, str) else list(args.c3d)
    reals = []
    for path in paths:
        if not os.path.isfile(path):
            raise RomoError("real take not found (the shared data folder is needed for this check)", path)
        reals.append(_real_markers(path, layout))
    real_feats = _merge([features(m, r, layout) for m, r in reals])
    gen = generated_markers(layout, args.takes, args.frames, args.seed, args.bvh)
    gen_feats = _merge([features(m, r, layout) for m, r in gen])
    metrics = {"real_frames": int(sum(len(m) for m, _ in reals)),
               "generated_frames": int(sum(len(m) for m, _ in gen))}
    metrics.update(compare(real_feats, gen_feats))
    metrics["rigid_pair_median_rel_error"] = rigid_pair_error(np.concatenate([m for m, _ in reals]), gen, layout)
    for name, (_, r) in real_feats.items():
        if name in ("speed", "accel"):
            metrics[f"median_{name}_real"] = float(np.nanmedian(r))
            metrics[f"median_{name}_generated"] = float(np.nanmedian(gen_feats[name][1]))
    if args.plots:
        metrics["plot"] = plot(real_feats, gen_feats, metrics, args.plots)
    return metrics
