"""``train layout --layout NEW --from SHIPPED --minutes 55``: a new layout's whole model set in one run.

Every labelling stage the layout needs, then the solver, each started from the ``--from``
layout's shipped models (training.layout_transfer) and fine-tuned on the new layout's
synthetic frames, within one time budget split by ``SHARES``. Without ``--from`` the same
stages train from random weights in the same budget (the comparison the model cards record).
Progress: one line per stage with the set's ETA, and each stage's own validation lines.
The set's wall clock and commands go into every card it wrote (``set``).
"""

import time

from ..body.layouts import load_layout
from ..labelling import networks as L
from .cards import eta, read_card, write_card

# budget shares: the body labeller has the most to learn (new and moved markers), the
# alignment and segmentation least (they see the same bodies as the source's)
SHARES = {"align": 1.0, "seg": 1.3, "body": 5.0, "hand": 1.3, "solve": 2.5}
FINE_TUNE_LR, SCRATCH_LR = 3e-4, 1e-3


def source_recipe(source):
    """(align target, tilt share, acro share) of the source's shipped labellers, so the new
    models train on what the started-from ones did; defaults without a source."""
    card = read_card(L.model_paths(source, "align")[1]) if source else {}
    t = card.get("training", {}) if isinstance(card.get("training"), dict) else {}
    return card.get("align_target") or "heading", float(t.get("tilt_prob") or 0.0), float(t.get("acro_share") or 0.0)


def plan(layout, minutes):
    """[(stage, minutes)] for the layout's stages and the solver."""
    names = L.stages(layout) + ["solve"]
    total = sum(SHARES[s] for s in names)
    return [(s, minutes * SHARES[s] / total) for s in names]


def train_set(layout_name, minutes, source=None, out_dir=None, ckpt_dir="checkpoints", seed=0, log=print,
              eval_every=60.0, absent=(0.0, 0), hard=0.0):
    from ..solving.solve import model_path
    from .label import train_stage
    from .solve_cli import _body_frame_of
    from .solve_train import train_solver
    layout = load_layout(layout_name)
    align, tilt, acro = source_recipe(source)
    lr = FINE_TUNE_LR if source else SCRATCH_LR
    steps = plan(layout, minutes)
    t0 = time.time()
    cards, done_min = {}, 0.0
    for k, (stage, m) in enumerate(steps):
        log(f"{layout.name}: {stage} ({k + 1}/{len(steps)}), {m:.1f} min;" + eta(t0, 60.0 * (minutes - done_min), time.time())
            .replace(" ETA", " set done at"), flush=True)
        if stage == "solve":
            frame = (_body_frame_of(source) if source else None) or "rigid"
            card = train_solver(layout, m, lr=lr, seed=seed, out_dir=out_dir, log=log, eval_every=eval_every,
                                ckpt_dir=ckpt_dir, body_frame=frame, acro=acro, init_from=source)
            cards[stage] = (card, model_path(layout.name, out_dir)[0][:-len(".onnx")])
        else:
            card = train_stage(layout, stage, m, lr=lr if stage != "hand" else lr * 2 / 3, seed=seed,
                               out_dir=out_dir, ckpt_dir=ckpt_dir, fresh=True, log=log, eval_every=eval_every,
                               align=align, tilt_prob=tilt, acro=acro, init_from=source, absent=absent, hard=hard)
            base = L.model_paths(layout.name, stage, out_dir)[0][:-len(".onnx")]
            cards[stage] = (card, base)
        done_min += m
    wall = (time.time() - t0) / 60.0
    record = {"command": f"train layout --layout {layout.name} --minutes {minutes:g}" + (f" --from {source}" if source else "")
              + f" --absent {absent[0]:g},{absent[1]} --hard-poses {hard:g}",
              "from": source, "wall_clock_minutes": round(wall, 1), "budget_minutes": minutes,
              "stages": {s: round(m, 1) for s, m in steps}, "threads": _threads()}
    for stage, (card, base) in cards.items():
        if card:
            card["set"] = record
            write_card(card, base + ".json", base + ".onnx")
    log(f"{layout.name}: model set done in {wall:.1f} min (budget {minutes:g})", flush=True)
    return record


def _threads():
    import torch
    return torch.get_num_threads()
