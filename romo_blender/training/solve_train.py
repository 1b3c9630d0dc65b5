"""Training of the solver networks (RoMo solving: joints J, twist [cos, sin], bone offsets S).

One residual MLP per part (body, left hand, right hand; see solving.part_specs), trained
on synthetic frames from ``synth.sample_frames`` normalised exactly as at run time
(``solving.normalise``). Loss as the paper's: lambda_pos ||J - J^||_2 (per point, cm) +
lambda_tw ||tw - tw^||_2 ([cos, sin]) + lambda_skel ||S - S^||_2 (per joint, cm).
The three parts are exported together as one ONNX graph, ``models/solve_<layout>.onnx``,
with a model card.
"""

import os
import time

import numpy as np
import torch
from torch import nn

from ..body.layouts import load_layout
from ..body.skeleton import JOINT_INDEX, JOINT_NAMES, forward_kinematics, make_skeleton
from ..constants import MODEL_DIR
from ..solving import solve as S
from ..synth.motion import acro_weights
from ..synth.takes import MotionPool, noise_config, sample_frames
from .cards import eta, write_card

CONFIGS = {"body": dict(width=512, blocks=3), "hand": dict(width=256, blocks=3)}
LAMBDA = {"pos": 1.0, "tw": 10.0, "skel": 1.0}
JITTER_FRACTION, JITTER_MAX = 0.4, 0.01  # share of frames with extra uniform jitter, its max (m)


class ResBlock(nn.Module):
    def __init__(self, w):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(w), nn.Linear(w, w), nn.GELU(), nn.Linear(w, w))

    def forward(self, x):
        return x + self.net(x)


class PartSolver(nn.Module):
    """Markers of one part (normalised, missing = 0) + visibility -> points, twist, offsets.
    Input and output standardisation live in buffers, so the ONNX graph works in metres."""

    def __init__(self, n_in, n_points, n_twist, n_off, width=512, blocks=3):
        super().__init__()
        self.n_points, self.n_twist, self.n_off = n_points, n_twist, n_off
        self.inp = nn.Linear(n_in * 4, width)
        self.blocks = nn.Sequential(*[ResBlock(width) for _ in range(blocks)])
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, n_points * 3 + n_twist * 2 + n_off * 3)
        self.register_buffer("x_mean", torch.zeros(n_in, 3))
        self.register_buffer("x_std", torch.ones(n_in, 3))
        self.register_buffer("p_mean", torch.zeros(n_points, 3))
        self.register_buffer("p_std", torch.ones(1))
        self.register_buffer("o_mean", torch.zeros(n_off, 3))
        self.register_buffer("o_std", torch.ones(1))

    def forward(self, x, vis):
        xn = (x - self.x_mean) / self.x_std * vis[..., None]
        h = self.inp(torch.cat([xn.flatten(1), vis], 1))
        y = self.head(self.norm(self.blocks(h)))
        B = x.shape[0]
        a, b = self.n_points * 3, self.n_points * 3 + self.n_twist * 2
        pts = y[:, :a].reshape(B, self.n_points, 3) * self.p_std + self.p_mean
        tw = y[:, a:b].reshape(B, self.n_twist, 2)
        tw = tw / torch.sqrt((tw * tw).sum(-1, keepdim=True) + 1e-8)
        off = y[:, b:].reshape(B, self.n_off, 3) * self.o_std + self.o_mean
        return pts, tw, off


class Combined(nn.Module):
    def __init__(self, parts):
        super().__init__()
        self.names = list(parts)
        self.parts = nn.ModuleDict(parts)

    def forward(self, *args):
        out = []
        for i, n in enumerate(self.names):
            out.extend(self.parts[n](args[2 * i], args[2 * i + 1]))
        return tuple(out)


# ---------------------------------------------------------------- data

_REF = make_skeleton()


def frame_targets(fb):
    """World joints [N, J, 3] and end sites [N, E, 3] of a FrameBatch (end sites along the
    reference end offsets, scaled like the leaf's own bone)."""
    G, P = forward_kinematics(fb.local_rot.astype(np.float64), fb.offsets.astype(np.float64),
                              fb.joints[:, 0].astype(np.float64))
    leaf = _REF.end_parents
    scale = np.linalg.norm(fb.offsets[:, leaf], axis=-1) / np.linalg.norm(_REF.offsets[leaf], axis=-1)
    E = P[:, leaf] + np.einsum("neij,ej->nei", G[:, leaf], _REF.end_offsets) * scale[..., None]
    return P, E


def observed_markers(fb, n_markers):
    X = np.zeros((len(fb.points), n_markers, 3))
    r, c = np.nonzero(fb.labels >= 0)
    X[r, fb.labels[r, c]] = fb.points[r, c]
    return X, fb.visible.copy()


def make_batch(layout, specs, rng, n, noise="production", pool=None):
    fb = sample_frames(layout, n, rng, noise=noise_config(noise), frames_per_subject=16, with_twist=True, pool=pool)
    X, vis = observed_markers(fb, layout.n_markers)
    jit = rng.random(n) < JITTER_FRACTION
    X[jit] += rng.uniform(0, 1, (jit.sum(), 1, 1)) * JITTER_MAX * rng.uniform(-1, 1, (jit.sum(),) + X.shape[1:])
    P, E = frame_targets(fb)
    out = {}
    for name, sp in specs.items():
        x, v, R, t = S.normalise(X, vis, sp)
        world = np.stack([P[:, JOINT_INDEX[p]] if p in JOINT_INDEX else E[:, S.END_NAMES.index(p)]
                          for p in sp.points], 1)
        tw = fb.twist[:, sp.twist_joints].astype(np.float64)
        out[name] = dict(x=x, vis=v, pts=S.to_local(world, R, t).astype(np.float32),
                         tw=np.stack([np.cos(tw), np.sin(tw)], -1).astype(np.float32),
                         off=fb.offsets[:, sp.offset_joints].astype(np.float32), R=R, t=t)
    return out


def _t(d):
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in d.items() if k in ("x", "vis", "pts", "tw", "off")}


def losses(model, b):
    pts, tw, off = model(b["x"], b["vis"])
    pos = torch.linalg.norm(pts - b["pts"], dim=-1).mean() * 100.0
    twl = torch.linalg.norm(tw - b["tw"], dim=-1).mean()
    skel = torch.linalg.norm(off - b["off"], dim=-1).mean() * 100.0
    return LAMBDA["pos"] * pos + LAMBDA["tw"] * twl + LAMBDA["skel"] * skel, (pos, twl, skel)


@torch.no_grad()
def evaluate(model, val):
    model.eval()
    e_pos, e_tw, e_off = [], [], []
    for b in val:
        pts, tw, off = model(b["x"], b["vis"])
        e_pos.append(torch.linalg.norm(pts - b["pts"], dim=-1).mean().item() * 100)
        ang = torch.atan2(tw[..., 1] * b["tw"][..., 0] - tw[..., 0] * b["tw"][..., 1],
                          (tw * b["tw"]).sum(-1))
        e_tw.append(torch.rad2deg(ang.abs()).mean().item())
        e_off.append(torch.linalg.norm(off - b["off"], dim=-1).mean().item() * 100)
    model.train()
    return {"point_error_cm": float(np.mean(e_pos)), "twist_error_deg": float(np.mean(e_tw)),
            "offset_error_cm": float(np.mean(e_off))}


def build(spec, kind):
    return PartSolver(spec.n_in, len(spec.points), len(spec.twist_joints), len(spec.offset_joints),
                      **CONFIGS[kind])


def fit_stats(model, b):
    x, v = torch.from_numpy(b["x"]), torch.from_numpy(b["vis"])
    n = v.sum(0).clamp(min=1)[:, None]
    mean = (x * v[..., None]).sum(0) / n
    std = torch.sqrt(((x - mean) ** 2 * v[..., None]).sum(0) / n).clamp(min=0.01)
    model.x_mean.copy_(mean)
    model.x_std.copy_(std)
    p = torch.from_numpy(b["pts"])
    model.p_mean.copy_(p.mean(0))
    model.p_std.copy_((p - p.mean(0)).std().clamp(min=1e-3).reshape(1))
    o = torch.from_numpy(b["off"])
    model.o_mean.copy_(o.mean(0))
    model.o_std.copy_((o - o.mean(0)).std().clamp(min=1e-4).reshape(1))


def onnx_solver_state(path) -> dict:
    """{parameter name: float32 array} of an exported solver (weights stored float16 are cast back,
    a tensor the exporter stored once for two parameters given to both)."""
    from .onnx_init import read_onnx
    model, inits = read_onnx(path)
    out = {(n[:-len("_fp16")] if n.endswith("_fp16") else n): a.astype(np.float32) for n, a in inits.items()}
    for node in model.graph.node:  # the exporter keeps one copy of equal tensors, the others Identity
        if node.op_type == "Identity" and node.input[0] in out:
            out[node.output[0]] = out[node.input[0]]
    return out


def start_from(models, layout, specs, source, body_frame, log=print) -> dict:
    """Load layout ``source``'s shipped solver into ``models`` (the parts both have), mapping
    input markers by training.layout_transfer; checks the loaded source reproduces its ONNX."""
    import onnxruntime as ort

    from ..errors import RomoError
    from . import layout_transfer as T
    src_layout = load_layout(source)
    path, _ = S.model_path(src_layout.name)
    if not os.path.isfile(path):
        raise RomoError(f"no solver to start from (looked for {path})")
    src_specs = S.part_specs(src_layout, body_frame)
    state = onnx_solver_state(path)
    mapping = T.marker_map(layout, src_layout)
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    have = {i.name[:-2] for i in sess.get_inputs() if i.name.endswith("_x")}
    done = {}
    for p, model in models.items():
        if p not in have or p not in src_specs:
            continue
        sp = src_specs[p]
        src = build(sp, "body" if p == "body" else "hand")
        src_state = {k: state[f"parts.{p}.{k}"] for k in src.state_dict()}
        src.load_state_dict({k: torch.from_numpy(v) for k, v in src_state.items()})
        feeds = {f"{q}_x": np.zeros((2, src_specs[q].n_in, 3), np.float32) for q in have}
        feeds |= {f"{q}_vis": np.ones((2, src_specs[q].n_in), np.float32) for q in have}
        feeds[f"{p}_x"] = np.random.default_rng(0).normal(size=(2, sp.n_in, 3)).astype(np.float32) * 0.2
        want = sess.run([f"{p}_points"], feeds)[0]
        with torch.no_grad():
            got = src.eval()(torch.from_numpy(feeds[f"{p}_x"]), torch.from_numpy(feeds[f"{p}_vis"]))[0].numpy()
        if not np.max(np.abs(got - want)) < 1e-3:
            raise RomoError(f"the {p} network loaded from the solver differs from it", path)
        new = T.solver_state(src_state, {k: v.numpy() for k, v in model.state_dict().items()},
                             [src_layout.names[i] for i in sp.markers], [layout.names[i] for i in specs[p].markers], mapping)
        model.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in new.items()})
        done[p] = T.describe(mapping, [layout.names[i] for i in specs[p].markers])
        log(f"{layout.name}/{p}: started from {os.path.basename(path)} ({len(done[p]['shared'])} markers shared, "
            f"new: {', '.join(done[p]['new']) or 'none'})")
    return {"model": os.path.relpath(path, os.path.dirname(MODEL_DIR)), "layout": src_layout.name, "parts": done}


def train_parts(layout, specs, parts, minutes, batch=256, lr=1e-3, seed=0, chunk=4096, log=print,
                eval_every=60.0, ckpt=None, resume=False, body_frame="yaw", acro=0.0, init_from=None):
    """Train the parts' networks together on shared synthetic frames for ``minutes``
    (one step of each per batch). ``ckpt``: checkpoint file written at every validation
    (and read first with ``resume``). ``init_from``: a layout whose shipped solver the parts
    start from (a resumed checkpoint wins). Returns (models, metrics, training info) per part."""
    torch.manual_seed(seed)
    sub = {p: specs[p] for p in parts}
    models = {p: build(specs[p], "body" if p == "body" else "hand") for p in parts}
    done = {}
    if resume and ckpt and os.path.isfile(ckpt):
        c = torch.load(ckpt, weights_only=False)
        for p in parts:
            if p in c["models"]:
                models[p].load_state_dict(c["models"][p])
                done[p] = c["steps"].get(p, 0)
        log(f"resumed {ckpt} ({', '.join(f'{p} {n} steps' for p, n in done.items())})")
        was = c.get("body_frame", "yaw")  # checkpoints before this key were all yaw-frame
        if was != body_frame and "body" in parts:
            log(f"note: the checkpoint's body network was trained in the {was!r} body frame and now "
                f"continues in {body_frame!r} (a warm start, as the shipped solver's recipe does)")
        seed = seed + 1000 * (1 + max(done.values(), default=0))  # new frames, not the same stream again
    # validation frames: own random stream and pose pool (the same frames every run, never trained on)
    vrng = np.random.default_rng(10_000 + seed)
    weights = acro_weights(acro)
    vpool = MotionPool(np.random.default_rng(20_000 + seed), size=4096, weights=weights)
    val_np = [make_batch(layout, sub, vrng, 1024, pool=vpool) for _ in range(2)]
    val = {p: [_t(b[p]) for b in val_np] for p in parts}
    rng = np.random.default_rng([seed, 1])
    # the default shared pool has no acrobatics; a run that wants them draws from its own
    pool = MotionPool(np.random.default_rng([seed, 2]), weights=weights) if weights else None
    data = make_batch(layout, sub, rng, chunk, pool=pool)
    for p in parts:
        if p not in done:  # resumed models keep their standardisation
            fit_stats(models[p], data[p])
    started = start_from({p: m for p, m in models.items() if p not in done}, layout, specs, init_from,
                         body_frame, log) if init_from and not done else None
    opts = {p: torch.optim.AdamW(models[p].parameters(), lr=lr, weight_decay=1e-5) for p in parts}
    budget = minutes * 60.0
    t0 = last = time.time()
    step, hist, run = 0, {p: [] for p in parts}, {p: [] for p in parts}
    best = {p: (1e9, None) for p in parts}
    fields = ("x", "vis", "pts", "tw", "off")
    while time.time() - t0 < budget:
        frac = (time.time() - t0) / budget
        if step and step % (2 * chunk // batch) == 0:  # fresh frames every second pass
            data = make_batch(layout, sub, rng, chunk, pool=pool)
        idx = rng.integers(0, chunk, batch)
        for p in parts:
            for g in opts[p].param_groups:
                g["lr"] = lr * min(1.0, (step + 1) / 300) * (0.02 + 0.98 * 0.5 * (1 + np.cos(np.pi * frac)))
            b = _t({k: v[idx] for k, v in data[p].items() if k in fields})
            loss, terms = losses(models[p], b)
            opts[p].zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(models[p].parameters(), 5.0)
            opts[p].step()
            run[p].append([loss.item()] + [x.item() for x in terms])
        step += 1
        if time.time() - last >= eval_every or time.time() - t0 >= budget:
            last = time.time()
            for p in parts:
                m = evaluate(models[p], val[p])
                score = m["point_error_cm"] + 0.05 * m["twist_error_deg"] + m["offset_error_cm"]
                if score < best[p][0]:
                    best[p] = (score, {k: v.clone() for k, v in models[p].state_dict().items()})
                r = np.mean(run[p][-100:], 0)
                log(f"{layout.name}/{p} step {step} {(last - t0) / 60:.1f} min loss {r[0]:.3f} "
                    f"(pos {r[1]:.3f} tw {r[2]:.4f} skel {r[3]:.3f}) val " +
                    " ".join(f"{k} {v:.3f}" for k, v in m.items()) + eta(t0, budget, last), flush=True)
                hist[p].append([step, round(last - t0), float(r[0]), m])
            if ckpt:
                os.makedirs(os.path.dirname(os.path.abspath(ckpt)), exist_ok=True)
                torch.save({"models": {p: (best[p][1] or models[p].state_dict()) for p in parts},
                            "steps": {p: done.get(p, 0) + step for p in parts}, "body_frame": body_frame}, ckpt)
    metrics, info = {}, {}
    for p in parts:
        if best[p][1] is not None:
            models[p].load_state_dict(best[p][1])
        metrics[p] = evaluate(models[p], val[p])
        info[p] = {"steps": done.get(p, 0) + step, "steps_this_run": step, "minutes": round((time.time() - t0) / 60, 1),
                   "history": hist[p]} | ({"started_from": started} if started else {})
    return models, metrics, info


def export(layout, specs, models, path):
    names = [p for p in ("body", "left_hand", "right_hand") if p in models]
    comb = Combined({n: models[n] for n in names}).eval()
    args, in_names, out_names, dyn = [], [], [], {}
    for n in names:
        k = specs[n].n_in
        args += [torch.zeros(2, k, 3), torch.ones(2, k)]
        in_names += [f"{n}_x", f"{n}_vis"]
        out_names += [f"{n}_points", f"{n}_twist", f"{n}_offsets"]
    for nm in in_names + out_names:
        dyn[nm] = {0: "frames"}
    torch.onnx.export(comb, tuple(args), path, dynamo=False, input_names=in_names, output_names=out_names,
                      dynamic_axes=dyn, opset_version=17)
    weights_to_fp16(path)


def weights_to_fp16(path, min_size=1024):
    """Store large weight matrices as float16 with a Cast back to float32 in the graph: half
    the file (the models ship under 10 MB), computation stays float32."""
    import onnx
    from onnx import helper, numpy_helper
    m = onnx.load(path)
    g = m.graph
    keep, casts = [], []
    for init in g.initializer:
        a = numpy_helper.to_array(init)
        if a.dtype == np.float32 and a.size >= min_size:
            h = numpy_helper.from_array(a.astype(np.float16), init.name + "_fp16")
            keep.append(h)
            casts.append(helper.make_node("Cast", [h.name], [init.name], to=onnx.TensorProto.FLOAT))
        else:
            keep.append(init)
    del g.initializer[:]
    g.initializer.extend(keep)
    nodes = casts + list(g.node)
    del g.node[:]
    g.node.extend(nodes)
    onnx.checker.check_model(m)
    onnx.save(m, path)


def train_solver(layout_name, minutes=20.0, batch=256, lr=1e-3, seed=0, out_dir=None, log=print,
                 eval_every=60.0, parts=None, ckpt_dir="checkpoints", resume=False, body_frame="yaw", acro=0.0,
                 init_from=None):
    layout = load_layout(layout_name)
    specs = S.part_specs(layout, body_frame)
    parts = parts or list(specs)
    ckpt = os.path.join(ckpt_dir, f"solve_{layout.name}.pt") if ckpt_dir else None
    models, metrics, training = train_parts(layout, specs, parts, minutes, batch, lr, seed, log=log,
                                            eval_every=eval_every, ckpt=ckpt, resume=resume, body_frame=body_frame,
                                            acro=acro, init_from=init_from)
    out_dir = out_dir or MODEL_DIR
    os.makedirs(out_dir, exist_ok=True)
    onnx_path, card_path = S.model_path(layout.name, out_dir)
    export(layout, specs, models, onnx_path)
    card = {
        "layout": layout.name, "markers": list(layout.names), "joint_order": list(JOINT_NAMES),
        "body_frame": body_frame,
        "parts": {p: {"input_markers": [layout.names[i] for i in specs[p].markers],
                      "frame_markers": [layout.names[specs[p].markers[i]] for i in specs[p].frame_markers],
                      "points": specs[p].points,
                      "twist_joints": [JOINT_NAMES[j] for j in specs[p].twist_joints],
                      "offset_joints": [JOINT_NAMES[j] for j in specs[p].offset_joints]} for p in models},
        "inputs": "per part: <part>_x float32 [N, K, 3] normalised markers (0 where missing), "
                  "<part>_vis float32 [N, K] (1 visible)",
        "outputs": "per part: <part>_points [N, P, 3] in the part frame (metres), <part>_twist [N, Jt, 2] "
                   "unit [cos, sin] about each rest bone axis, <part>_offsets [N, Jo, 3] bone offsets (m)",
        "normalisation": S.NORMALISATION,
        "architecture": {p: {"type": "residual MLP", **CONFIGS["body" if p == "body" else "hand"]} for p in models},
        "parameters": int(sum(x.numel() for m in models.values() for x in m.parameters())),
        "loss": {"lambda": LAMBDA, "form": "mean per-point L2 (cm) + L2 of [cos, sin] + per-joint L2 (cm)"},
        "training": {p: {k: v for k, v in training[p].items() if k != "history"} for p in models}
        | {"batch_frames": batch, "lr": lr, "optimizer": "AdamW wd 1e-5, warm-up + cosine", "seed": seed,
           "noise": "production", "frames_per_subject": 16, "acro_share": acro,
           "jitter_augmentation": f"{JITTER_FRACTION:.0%} of frames +-U(0, {JITTER_MAX * 100:g} cm)",
           "data": "romo_blender.synth.takes.sample_frames", "threads": torch.get_num_threads(),
           "torch": torch.__version__},
        "metrics": {"validation": metrics, "note": "per frame, production noise + jitter augmentation, "
                    "part-frame errors before IK"},
        "history": {p: training[p]["history"] for p in models},
    }
    write_card(card, card_path, onnx_path)
    log(f"wrote {onnx_path} ({card['onnx_bytes'] / 1e6:.1f} MB) and {card_path}")
    return card
