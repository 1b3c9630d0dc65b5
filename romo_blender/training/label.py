"""Training of the labelling stages on on-the-fly synthetic frames.

Stages: ``align`` (heading rotation), ``seg`` (body / left / right hand), ``body`` and
``hand`` (part labellers; the left hand is mirrored onto the right-hand network), and
``single``: the SOMA-style baseline, one labeller for every marker of the world cloud.
Each stage trains on ground-truth inputs of the earlier stages, perturbed the way the
earlier stage errs (heading off by a few degrees; ghosts go to the part of their nearest
marker, as the segmentation does with them).
"""

import os
import time

import numpy as np
import torch

from ..body.layouts import load_layout
from ..constants import MODEL_DIR
from ..errors import RomoError
from ..labelling import networks as L
from ..synth.motion import ACRO_KINDS, OPT_IN, opt_in_weights
from ..synth.takes import MotionPool, noise_config, sample_frames
from . import real_frames
from .cards import eta, read_card, write_card
from .nets import AlignNet, LabelNet, SegNet, align_loss, label_loss

CONFIGS = {
    "align": dict(c=48, layers=4, heads=4, k=8),
    "seg": dict(c=48, layers=4, heads=4, k=8),
    "body": dict(c=64, layers=4, heads=4, k=8, iters=10),
    "hand": dict(c=64, layers=4, heads=4, k=6, iters=10),
    L.SINGLE: dict(c=64, layers=4, heads=4, k=8, iters=10),  # the baseline: the body labeller's size
}
NOISE_MIX = ("production", "grab")
YAW_NOISE_DEG = (5.0, 20.0, 0.3)  # heading error fed to later stages: sd 5 deg, 30% of frames sd 20 deg
# (the alignment networks err ~10 deg on average after short training)
CHECKPOINTS = "checkpoints"
HAND_CONTEXT_M = 0.15  # body points this close to a hand's median join its cloud as context
# hand points this close (m) to a body point join the body cloud, each with this probability,
# as points to leave unlabelled: at run time the points the segmentation is unsure about
# join the body cloud too, so a body marker segmented as hand can still be labelled
BODY_CONTEXT = (0.08, 0.3)


def build(stage, layout, local=True, size=None, wrist=False):
    """(network, its config) of a stage; ``size`` (width, layers) replaces the stage's own;
    ``wrist``: a hand network that also labels the hand's own body markers (stage_labels)."""
    cfg = dict(CONFIGS[stage])
    if size is not None:
        cfg["c"], cfg["layers"] = int(size[0]), int(size[1])
    if not local:  # the ablation of Table 2: attention layers only
        cfg["local"] = False
    if stage == "align":
        return AlignNet(**cfg), cfg
    if stage == "seg":
        return SegNet(**cfg), cfg
    n = len(L.stage_labels(layout, stage, wrist))
    return LabelNet(n, **cfg), cfg


def _distances_to(pts, targets):
    """Distance [B, P, P] from every point to every ``targets`` point [B, P] (inf elsewhere)."""
    d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1)
    return np.where(targets[:, None, :], d, np.inf)


def _ghost_parts(pts, mask, lab, part_index):
    """Part of every point: its marker's part; a ghost takes its nearest marker's part."""
    part = np.where(lab >= 0, part_index[np.maximum(lab, 0)], -1)
    g = (lab == -1) & mask
    if g.any():
        near = np.take_along_axis(part, _distances_to(pts, lab >= 0).argmin(2), 1)
        part = np.where(g, near, part)
    return np.where(mask, part, -1)


def near_points(pts, mask, sel, others, radius):
    """``others`` points [B, P] within ``radius`` of some ``sel`` point."""
    return others & mask & (_distances_to(pts, sel & mask).min(2) < radius)


def axis_angle(axis, angle):
    """Rotation matrices [n, 3, 3] (Rodrigues) about unit axes [n, 3] by angles [n]."""
    x, y, z = axis.T
    K = np.zeros((len(angle), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 0], K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = -z, y, z, -x, -y, x
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return (np.eye(3)[None] + s * K + (1 - c) * K @ K).astype(np.float32)


def drop_absent(points, mask, lab, body, absent, rng):
    """Markers a lab never placed or that fell off: in a share ``absent[0]`` of the frames, 1 to
    ``absent[1]`` random body markers are not in the cloud at all (a reduced Plug-in Gait set has
    no thigh or shank markers; with its shank marker gone a knee marker was taken for it)."""
    hit = rng.random(len(points)) < absent[0]
    gone = np.zeros_like(mask)
    for b in np.flatnonzero(hit):
        k = rng.integers(1, int(absent[1]) + 1)
        gone[b] = np.isin(lab[b], rng.choice(body, size=min(k, len(body)), replace=False))
    mask = mask & ~gone
    return np.where(mask[..., None], points, 0.0).astype(points.dtype), mask


def make_batch(layout, stage, rng, n, noise=None, align="heading", tilt_prob=0.0, pool=None,
               yaw_noise=YAW_NOISE_DEG, hand_context=HAND_CONTEXT_M, body_context=None,
               real=None, real_share=0.0, absent=(0.0, 0), wrist=False):
    """Numpy batch for one stage: dict with pts, mask and the stage's target.

    ``align``: the canonical frame, "heading" (rotation about +Z only) or "root" (the
    root joint's full global rotation). ``tilt_prob``: share of frames turned as a whole
    about a random horizontal axis by up to 180 degrees (flips, cartwheels, lying down:
    poses the procedural motion doesn't make). ``real``: RealFrames, whose frames make a
    batch with probability ``real_share`` (training.real_frames). ``absent`` (share, most): that
    share of the synthetic frames lacks 1 to ``most`` body markers altogether (``drop_absent``).
    ``wrist``: the hand stage's targets include the hand's own body markers (IHAND, OHAND: in its
    cloud as context, labelled instead of left null)."""
    if real is not None and rng.random() < real_share:
        points, mask, lab, root = real_frames.sample(real, n, rng, layout.n_markers + 3 * len(L.stages(layout)))
    else:
        cfg = noise_config(noise or NOISE_MIX[rng.integers(len(NOISE_MIX))])
        fb = sample_frames(layout, n, rng, noise=cfg, frames_per_subject=8, pool=pool)
        points, mask, lab, root = fb.points, fb.mask, fb.labels.astype(np.int64), fb.local_rot[:, 0]
        if absent[0] > 0:
            points, mask = drop_absent(points, mask, lab, layout.part_markers("body"), absent, rng)
    pts, _ = L.centre(points, mask)
    if tilt_prob > 0:
        phi = rng.uniform(0, 2 * np.pi, n)
        ang = np.where(rng.random(n) < tilt_prob, rng.uniform(0, np.pi, n), 0.0)
        Q = axis_angle(np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], 1), ang)
        pts = np.where(mask[..., None], np.einsum("bij,bpj->bpi", Q, pts), 0).astype(np.float32)
        root = Q @ root
    if stage == L.SINGLE:  # the baseline sees the centred world cloud: no alignment, no parts
        return dict(pts=pts, mask=mask, target=np.where(mask, lab, -2))
    R = L.heading_matrix(root) if align == "heading" else root.astype(np.float32)
    if stage == "align":
        return dict(pts=pts, mask=mask, target=R)
    sd = np.where(rng.random(n) < yaw_noise[2], yaw_noise[1], yaw_noise[0])
    Rn = R @ L.yaw_matrices(np.radians(rng.standard_normal(n) * sd))
    if align == "root":  # the root-frame alignment also errs in tilt
        ax = rng.standard_normal((n, 3))
        Rn = Rn @ axis_angle(ax / np.linalg.norm(ax, axis=1, keepdims=True), np.radians(rng.standard_normal(n) * 5))
    pts = L.rotate_into(pts, mask, Rn)
    part = _ghost_parts(pts, mask, lab, layout.part_index)
    if stage == "seg":
        return dict(pts=pts, mask=mask, target=np.where(mask, part, -100))
    if stage == "body":
        jobs = [(0, False, layout.part_markers("body"))]
    else:
        right, left = L.hand_columns(layout, L.stage_labels(layout, "hand", wrist))
        jobs = [(2, False, right), (1, True, left)]
    out = []
    for p, mirror, cols in jobs:
        to_local = np.full(layout.n_markers + 2, -1, np.int64)  # index -1/-2 wrap to the tail
        to_local[cols] = np.arange(len(cols))
        sel = part == p
        if stage == "hand" and hand_context:  # wrist/forearm points, to be left unlabelled
            sel = L.with_context(pts, mask, sel, part == 0, hand_context)
        if stage == "body" and body_context:  # hand points at the body's edge, to be left unlabelled
            sel = sel | (near_points(pts, mask, sel, part > 0, body_context[0]) & (rng.random(sel.shape) < body_context[1]))
        q, qm, idx = L.gather_part(pts, mask, sel, mirror)
        ql = np.where(qm, to_local[np.take_along_axis(lab, np.maximum(idx, 0), 1)], -2)
        out.append((q, qm, ql))
    Q = max(o[0].shape[1] for o in out)
    pad = lambda a, v: np.pad(a, [(0, 0), (0, Q - a.shape[1])] + [(0, 0)] * (a.ndim - 2), constant_values=v)
    return dict(pts=np.concatenate([pad(o[0], 0) for o in out]), mask=np.concatenate([pad(o[1], False) for o in out]),
                target=np.concatenate([pad(o[2], -2) for o in out]))


def _t(b):
    return (torch.from_numpy(b["pts"]), torch.from_numpy(b["mask"].astype(np.float32)),
            torch.from_numpy(b["target"]))


def loss_of(stage, model, b):
    pts, mask, tgt = _t(b)
    if stage == "align":
        return align_loss(model(pts, mask), tgt)
    if stage == "seg":
        return torch.nn.functional.cross_entropy(model(pts, mask).reshape(-1, 3), tgt.reshape(-1), ignore_index=-100)
    z, _ = model(pts, mask)
    return label_loss(z, tgt, mask, z.shape[2] - 1)


def macro_f1(true, pred, n_labels):
    """Macro F1 (percent) over labels 0..n-1 of point arrays; -1 = null. A ghost
    labelled as marker j is a false positive of j; a marker left null a false negative."""
    f1 = []
    for j in range(n_labels):
        tp = np.sum((pred == j) & (true == j))
        fp = np.sum((pred == j) & (true != j))
        fn = np.sum((pred != j) & (true == j))
        if tp + fp + fn:
            f1.append(2 * tp / (2 * tp + fp + fn))
    return 100.0 * float(np.mean(f1)) if f1 else float("nan")


@torch.no_grad()
def evaluate(stage, model, val):
    model.eval()
    out = {}
    if stage == "align":
        errs = []
        for b in val:
            pts, mask, tgt = _t(b)
            R = L.project_so3(model(pts, mask).numpy())
            rel = np.einsum("bji,bjk->bik", R, b["target"])
            errs.append(np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))))
        e = np.concatenate(errs)
        out = {"yaw_err_mean_deg": float(e.mean()), "yaw_err_p99_deg": float(np.percentile(e, 99)),
               "score": -float(e.mean())}
    elif stage == "seg":
        ok = tot = 0
        for b in val:
            pts, mask, tgt = _t(b)
            pr = model(pts, mask).argmax(2).numpy()
            m = b["mask"]
            ok += np.sum((pr == b["target"]) & m)
            tot += m.sum()
        out = {"seg_acc": 100.0 * ok / tot}
        out["score"] = out["seg_acc"]
    else:
        t_all, p_all = [], []
        for b in val:
            pts, mask, tgt = _t(b)
            z, _ = model(pts, mask)
            s = np.exp(z[:, :-1].numpy())
            pr = L.one_to_one(s, b["mask"])
            t_all.append(b["target"][b["mask"]])
            p_all.append(pr[b["mask"]])
        t, p = np.concatenate(t_all), np.concatenate(p_all)
        n = z.shape[2] - 1
        out = {"f1": macro_f1(t, p, n), "acc": 100.0 * float(np.mean(p[t >= 0] == t[t >= 0])),
               "ghost_null": 100.0 * float(np.mean(p[t < 0] == -1)) if np.any(t < 0) else None}
        out["score"] = out["f1"]
    model.train()
    return out


def export_onnx(stage, model, path):
    model.eval()
    P = 40
    pts = torch.randn(2, P, 3) * 0.3
    mask = torch.ones(2, P)
    mask[1, 30:] = 0
    outs = ["A"] if stage == "align" else (["logits"] if stage == "seg" else ["log_assign", "features"])
    dyn = {"points": {0: "batch", 1: "points"}, "mask": {0: "batch", 1: "points"}}
    for o in outs:
        dyn[o] = {0: "batch"} if o == "A" else {0: "batch", 1: "points"}
    torch.onnx.export(model, (pts, mask), path, dynamo=False, input_names=["points", "mask"],
                      output_names=outs, dynamic_axes=dyn, opset_version=17)
    model.train()


def start_from_onnx(model, layout, stage, source, local=True, wrist=False) -> dict:
    """Load the ONNX model of ``stage`` from ``source`` (a layout name: the shipped models; or a
    model folder) into ``model``; returns what it was (path, its training minutes and steps).
    A source layout other than ``layout`` is mapped marker by marker (training.layout_transfer)."""
    from .onnx_init import load_onnx_weights
    folder = source if os.path.isdir(source) else MODEL_DIR
    name = layout.name if os.path.isdir(source) else source
    onnx_path, card_path = L.model_paths(name, stage, folder)
    if not os.path.isfile(onnx_path):
        raise RomoError(f"no {stage} model to start from (looked for {onnx_path})")
    rng = np.random.default_rng(0)
    probe = ((rng.normal(size=(2, 40, 3)) * 0.3).astype(np.float32), np.ones((2, 40), np.float32))
    shared = None
    src_layout = layout if name == layout.name else load_layout(name)
    # a hand network may label its wrist's body markers too (its card's label order says)
    card = read_card(card_path)
    src_wrist = stage == "hand" and card.get("label_order") == L.stage_labels(src_layout, stage, True)
    if name == layout.name and src_wrist == wrist:
        load_onnx_weights(model, onnx_path, probe)
    else:  # another label set: load the network as itself, then map its label heads (new ones stay new)
        from . import layout_transfer as T
        src, _ = build(stage, src_layout, local, wrist=src_wrist)
        load_onnx_weights(src, onnx_path, probe)
        new_labels, src_labels = L.stage_labels(layout, stage, wrist), L.stage_labels(src_layout, stage, src_wrist)
        mapping = T.marker_map(layout, src_layout) if src_layout is not layout else \
            {n: (n, "same name") for n in new_labels}
        state = T.label_state({k: v.numpy() for k, v in src.state_dict().items()},
                              {k: v.numpy() for k, v in model.state_dict().items()}, src_labels, new_labels, mapping)
        model.load_state_dict({k: torch.as_tensor(np.array(v)) for k, v in state.items()})
        if src_layout is not layout:
            shared = T.describe(mapping, new_labels if new_labels is not None else layout.names)
    trained = card.get("training", {})
    if isinstance(trained, str):  # older cards hold it as text
        trained = {}
    out = {"model": os.path.relpath(onnx_path, os.path.dirname(MODEL_DIR)),
           "minutes": trained.get("minutes"), "steps": trained.get("steps")}
    return out | ({"layout": name, "markers": shared} if shared else {})


def train_stage(layout_name, stage, minutes, batch=64, lr=1e-3, seed=0, val_frames=512,
                out_dir=None, ckpt_dir=CHECKPOINTS, fresh=False, log=print, eval_every=60.0,
                align="heading", tilt_prob=0.0, local=True, yaw_noise=YAW_NOISE_DEG,
                hand_context=HAND_CONTEXT_M, body_context=BODY_CONTEXT, acro=0.0, hard=0.0, init_from=None,
                real_takes=(), real_share=0.0, absent=(0.0, 0), real_naming=None, size=None, rom=0.0,
                val_rom=0.0, wrist=False):
    """``init_from``: a layout name or model folder whose shipped ONNX model of this stage the
    network starts from (fine-tuning; ignored when a checkpoint is resumed). ``real_takes``:
    labelled C3D files whose frames make ``real_share`` of the training batches (validation
    stays synthetic, so it chooses the checkpoint without the real takes). ``rom``: share of the
    training poses from calibration ROMs (synth.rom; validation keeps the procedural poses unless
    ``val_rom``: the share of the validation poses from ROMs, for a network that only labels ROMs,
    a variant's rom/ folder, whose checkpoint should be chosen on the frames it will label).
    ``wrist``: the hand network also labels the hand's own body markers (stage_labels)."""
    layout = load_layout(layout_name)
    wrist = bool(wrist) and stage == "hand"
    if stage != "body" or "hand" not in L.stages(layout) or not (body_context and body_context[1] > 0):
        body_context = None
    torch.manual_seed(seed)
    model, cfg = build(stage, layout, local, size, wrist)
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=5e-5)
    os.makedirs(ckpt_dir, exist_ok=True)
    ckpt = os.path.join(ckpt_dir, f"{layout.name}_{stage}.pt")
    state = {"step": 0, "seconds": 0.0, "best": -1e9, "history": []}
    if os.path.isfile(ckpt) and not fresh:
        c = torch.load(ckpt, weights_only=False)
        model.load_state_dict(c["model"])
        opt.load_state_dict(c["opt"])
        state = c["state"]
        log(f"resumed {ckpt} at step {state['step']} ({state['seconds'] / 60:.1f} min)")
    elif init_from:
        state["started_from"] = start_from_onnx(model, layout, stage, init_from, local, wrist)
        log(f"started from {state['started_from']['model']} (its training: {state['started_from']['minutes']} min)")
    mode = [align, tilt_prob, list(yaw_noise), hand_context] + ([list(body_context)] if body_context else [])
    mode += [["acro", acro, list(ACRO_KINDS)]] if acro else []
    mode += [["hard", hard, list(OPT_IN["hard"])]] if hard else []
    mode += [["placement", layout.placement]] if layout.placement else []
    mode += [["absent", list(absent)]] if absent[0] > 0 else []
    mode += [["rom", rom]] if rom else []
    mode += [["val_rom", val_rom]] if val_rom else []
    mode += [["wrist_labels", True]] if wrist else []
    if os.path.isfile(ckpt) and not fresh and state.get("mode", ["heading", 0.0]) != mode:
        state["best"] = -1e9  # scores under another canonical frame / data don't compare
    state["mode"] = mode
    # validation frames: their own random stream and pose pool, so every run of a stage
    # validates on the same frames (and never trains on them)
    vrng = np.random.default_rng(10_000 + seed)
    weights = opt_in_weights(acro, hard)
    vpool = MotionPool(np.random.default_rng(20_000 + seed), size=4096, weights=weights, rom_share=val_rom)
    val = [make_batch(layout, stage, vrng, 128, noise, align, tilt_prob, vpool, yaw_noise, hand_context, body_context,
                      wrist=wrist) for noise in NOISE_MIX for _ in range(val_frames // 256)]
    rng = np.random.default_rng([seed, state["step"]])
    # the default shared pool has no acrobatics; a run that wants them draws from its own
    pool = MotionPool(np.random.default_rng([seed, 1, state["step"]]), weights=weights, rom_share=rom) \
        if weights or rom else None
    # real_naming: read_takes' up_axis / aliases / swapped for takes of another lab's naming
    naming = real_naming or {}
    real = real_frames.read_takes(real_takes, layout, **naming) if real_takes and real_share > 0 else None
    if real is not None:
        log(f"real frames: {real.n_frames} from {len(real_takes)} takes, {100 * real_share:g} % of the batches")
    budget = minutes * 60.0
    t0 = time.time()
    last_eval = t0
    best_state = {k: v.clone() for k, v in model.state_dict().items()}
    if os.path.isfile(ckpt) and not fresh and "best_model" in c:
        best_state = c["best_model"]  # --minutes 0 re-exports the best model so far
    metrics = evaluate(stage, model, val) if state["step"] or "started_from" in state else {"score": -1e9}
    if state["step"] == 0 and "started_from" in state:  # the model started from is the one to beat
        state["best"] = metrics["score"]
        log(f"{layout.name}/{stage} start val " + " ".join(f"{k} {v:.3f}" for k, v in metrics.items()
                                                           if k != "score" and v is not None), flush=True)
    losses = []
    while True:
        el = time.time() - t0
        if el >= budget:
            break
        frac = el / budget
        for g in opt.param_groups:  # warm-up then cosine decay within this run's budget
            g["lr"] = lr * min(1.0, (state["step"] + 1) / 200) * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * frac)))
        b = make_batch(layout, stage, rng, batch, None, align, tilt_prob, pool, yaw_noise=yaw_noise,
                       hand_context=hand_context, body_context=body_context, real=real, real_share=real_share,
                       absent=absent, wrist=wrist)
        loss = loss_of(stage, model, b)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
        state["step"] += 1
        now = time.time()
        if now - last_eval >= eval_every or now - t0 >= budget:
            metrics = evaluate(stage, model, val)
            state["seconds"] += now - last_eval
            last_eval = now
            shown = " ".join(f"{k} {v:.3f}" for k, v in metrics.items() if k != "score" and v is not None)
            log(f"{layout.name}/{stage} step {state['step']} {state['seconds'] / 60:.1f} min "
                f"loss {np.mean(losses[-50:]):.4f} val {shown}" + eta(t0, budget, now), flush=True)
            state["history"].append([state["step"], round(state["seconds"]), float(np.mean(losses[-50:])), metrics])
            if metrics["score"] >= state["best"]:
                state["best"] = metrics["score"]
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
            torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "state": state, "config": cfg,
                        "best_model": best_state}, ckpt)
    if state["step"] == 0:
        return None
    if state["history"] and state["best"] > metrics["score"]:
        model.load_state_dict(best_state)
        metrics = evaluate(stage, model, val)
    out_dir = out_dir or MODEL_DIR
    os.makedirs(out_dir, exist_ok=True)
    onnx_path, card_path = L.model_paths(layout.name, stage, out_dir)
    export_onnx(stage, model, onnx_path)
    card = {
        "layout": layout.name, "markers": list(layout.names), "stage": stage,
        "label_order": L.stage_labels(layout, stage, wrist),
        "inputs": {"points": "float32 [B, P, 3]", "mask": "float32 [B, P], 1 real, 0 padding (P >= %d)" % L.MIN_POINTS},
        "outputs": {"align": {"A": "float32 [B, 3, 3], project onto SO(3); heading rotation"},
                    "seg": {"logits": "float32 [B, P, 3]: body, left_hand, right_hand"}}.get(
            stage, {"log_assign": "float32 [B, P+1, N+1] log Sinkhorn probabilities, last row/col dustbin",
                    "features": "float32 [B, P, F] per-point features"}),
        "normalisation": L.NORMALISATION,
        "align_target": align,
        "mirror": "left hand mirrored (x -> -x) onto the right-hand label order" if stage == "hand" else None,
        "hand_context_m": hand_context if stage == "hand" and hand_context else None,
        "body_context": {"train_radius_m": body_context[0], "train_share": body_context[1],
                         "seg_unsure": L.SEG_UNSURE} if body_context else None,
        "architecture": {"type": type(model).__name__, **cfg,
                         "blocks": "alternating self-attention / local aggregation (kNN in feature space)"
                         if cfg.get("local", True) else "self-attention only (local aggregation ablated)"},
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "training": {"steps": state["step"], "minutes": round(state["seconds"] / 60, 1), "batch_frames": batch,
                     "lr": lr, "optimizer": "Adam wd 5e-5, cosine per run", "seed": seed,
                     "noise_mix": list(NOISE_MIX), "frames_per_subject": 8,
                     "yaw_noise_deg": list(yaw_noise) if stage != "align" else None,
                     "ghost_parts": "nearest marker's part", "tilt_prob": tilt_prob,
                     "acro_share": acro, "hard_pose_share": hard, "rom_share": rom,
                     **({"placement_share": layout.placement["probability"]} if layout.placement else {}),
                     **({"validation_rom_share": val_rom} if val_rom else {}),
                     "data": "romo_blender.synth.takes.sample_frames",
                     "threads": torch.get_num_threads(), "torch": torch.__version__,
                     "started_from": state.get("started_from"),
                     "real_takes": [os.path.basename(p) for p in real_takes] if real is not None else [],
                     "real_share": real_share if real is not None else 0.0,
                     "real_naming": naming if real is not None and naming else None,
                     "absent_markers": {"share": absent[0], "most": absent[1]} if absent[0] > 0 else None},
        "metrics": {"validation": {k: v for k, v in metrics.items() if k != "score"},
                    "validation_frames": val_frames, "note": "per-frame, ground-truth inputs from earlier stages"},
    }
    write_card(card, card_path, onnx_path)
    log(f"exported {onnx_path} ({card['onnx_bytes'] / 1e6:.2f} MB) val {metrics}")
    return card
