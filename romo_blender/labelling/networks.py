"""Per-frame labelling with the RoMo networks (paper: "Point Cloud Pre-processing"),
run with onnxruntime + numpy only.

Pipeline per frame (batched over frames):

1. centre the cloud on its median; the alignment network predicts a 3x3 matrix that is
   projected onto SO(3) by SVD; the cloud is rotated into the body's heading frame
   (the networks are trained against the root's heading, a rotation about +Z);
2. the segmentation network splits points into body / left hand / right hand (layouts
   without hands skip it);
3. each part is centred on its own median and labelled by its part network (the left
   hand is mirrored in x and labelled by the right-hand network); each network ends in a
   log-domain Sinkhorn with a dustbin row and column, so a point may be null;
4. scores of the parts are assembled into [T, P, N + 1] and each label is kept by its
   most confident point only (one-to-one; the others become null).

By default the labels then go through tracklets (``tracklets.label_tracklets``);
``per_frame=True`` stops at step 4.

Models live in ``models/`` as ``<layout>_<stage>.onnx`` with a card
``<layout>_<stage>.json`` (layout, label order, normalisation, training, metrics).
"""

import json
import os
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from ..body.layouts import Layout, load_layout
from ..constants import MODEL_DIR
from ..errors import RomoError
from ..onnx_sessions import run as run_network, session as open_session, side_by_side, under_config
from ..tracking.votes import probabilities
from .heading_track import FIT_MARGIN as ALIGN_FIT_MARGIN, alignment_outliers
from .keyed_alignment import KEY_RATE_HZ, key_stride, span_rotations
from .top_scores import TopScores

MIN_POINTS = 12  # clouds are padded to at least this (kNN needs more points than neighbours)
CHUNK = 256  # frames labelled together (the flip guard's batch); onnx_sessions splits its calls
HEADINGS = 4  # heading candidates tried per frame by heading-frame models (see label_frames)
SEG_UNSURE = 0.03  # a point at least this probably of another part may change to it (see label_frames)
RETRY_MARGIN = 0.05  # frames fitting this much worse than the batch's best try the other headings
# A take whose hands the segmentation finds at most this many points in (median over probe
# frames, the fuller hand) has no finger markers: a body-only capture of a layout with hands.
# Its back-of-hand and wrist markers are then all the hands hold, and the hand network (trained
# on ten-marker hands) takes them for fingers, so every point goes to the body network.
FINGERLESS_MAX_POINTS = 5
FINGER_PROBE_FRAMES = 32
NORMALISATION = ("points in metres, Z up; centred on the per-frame median of the real points, "
                 "rotated into the heading frame by the alignment model (R^T p), part clouds "
                 "re-centred on their own median; left hand mirrored x -> -x; padding rows 0, mask 0")


# ---------------------------------------------------------------- numpy pre-processing (shared with training)

def masked_median(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-frame median [B, 3] of the real points (0 for an empty frame): np.nanmedian's
    values bit for bit (tests/labelling/test_masked_median.py), by one sort with the other
    points after every real one; nanmedian's masked-array path was ~4x slower."""
    if points.shape[1] == 0:
        return np.zeros((len(points), 3), np.float32)
    real = mask[..., None] & ~np.isnan(points)
    s = np.sort(np.where(real, points, np.inf), axis=1)
    count = real.sum(1)  # [B, 3]
    lo = np.take_along_axis(s, (np.maximum(count - 1, 0) // 2)[:, None], 1)[:, 0]
    hi = np.take_along_axis(s, np.minimum(np.maximum(count, 1) // 2, points.shape[1] - 1)[:, None], 1)[:, 0]
    return np.where(count > 0, (lo + hi) / 2, 0).astype(np.float32)


def centre(points, mask):
    c = masked_median(points, mask)
    return np.where(mask[..., None], points - c[:, None], 0).astype(np.float32), c


def heading_matrix(root_rot: np.ndarray) -> np.ndarray:
    """Rotation about +Z [B, 3, 3] taking the template's forward (-Y) to the root's
    horizontal forward direction: the alignment target (yaw only)."""
    f = root_rot[:, :, 1] * -1.0  # R @ (0, -1, 0)
    yaw = np.arctan2(f[:, 0], -f[:, 1])
    return yaw_matrices(yaw)


def yaw_matrices(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3), dtype=np.float32)
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1
    return R


def project_so3(a: np.ndarray) -> np.ndarray:
    """Nearest rotation [B, 3, 3] to each 3x3 matrix (SVD, determinant fixed to +1)."""
    u, _, vt = np.linalg.svd(a.astype(np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    return (u @ vt).astype(np.float32)


def rotate_into(points, mask, R):
    """p' = R^T p for every point (rows: p @ R)."""
    return np.where(mask[..., None], points @ R, 0).astype(np.float32)


def gather_part(points, mask, sel, mirror=False, min_points=MIN_POINTS):
    """Part cloud: the points where ``sel`` [B, P] holds, compacted to the front, padded to
    max(count, min_points), centred on the part median, mirrored in x for a left hand.
    Returns (pts [B, Q, 3], mask [B, Q], index [B, Q] into P, -1 = padding)."""
    sel = sel & mask
    B, P = sel.shape
    Q = max(int(sel.sum(1).max(initial=0)), min_points)
    if Q > P:
        points = np.concatenate([points, np.zeros((B, Q - P, 3), points.dtype)], 1)
        sel = np.concatenate([sel, np.zeros((B, Q - P), bool)], 1)
    order = np.argsort(~sel, axis=1, kind="stable")[:, :Q]
    rows = np.arange(B)[:, None]
    m = sel[rows, order]
    pts = np.where(m[..., None], points[rows, order], 0).astype(np.float32)
    if mirror:
        pts[..., 0] *= -1
    pts, _ = centre(pts, m)
    return pts, m, np.where(m, order, -1)


def with_context(points, mask, sel, others, radius):
    """``sel`` [B, P] plus the ``others`` points within ``radius`` (m) of the part's median.
    A hand cloud alone, centred, does not show which way the hand faces; the wrist and
    forearm markers next to it do, so the hand labeller sees them too (as points it must
    leave unlabelled)."""
    sel = sel & mask
    c = masked_median(points, sel)
    near = np.linalg.norm(points - c[:, None], axis=-1) < radius
    return sel | (others & mask & near & sel.any(1, keepdims=True))


def hand_mirror_map(layout: Layout) -> np.ndarray:
    """For each left-hand marker (layout order) the position of its right-hand twin in
    the right-hand label order; a RomoError when the hands don't pair by L/R prefix."""
    right = [layout.names[i] for i in layout.part_markers("right_hand")]
    out = []
    for i in layout.part_markers("left_hand"):
        n = layout.names[i]
        twin = "R" + n[1:] if n[:1] == "L" else None
        if twin not in right:
            raise RomoError(f"layout {layout.name!r}: left-hand marker {n!r} has no right-hand twin {twin!r}")
        out.append(right.index(twin))
    if len(out) != len(right):
        raise RomoError(f"layout {layout.name!r}: hands have different marker counts")
    return np.array(out, dtype=np.int64)


SINGLE = "single"  # the SOMA-style baseline: one network for every marker, no alignment or segmentation
PIPELINES = ("romo", SINGLE)


def stages(layout: Layout):
    """Model stages a layout needs: align, seg (only with hands), body, hand (only with hands)."""
    has_hands = len(layout.part_markers("right_hand")) > 0
    return ["align", "seg", "body", "hand"] if has_hands else ["align", "body"]


def stage_labels(layout: Layout, stage: str, wrist: bool = False):
    """Label order a stage's model outputs (marker names), or None for align/seg. ``wrist``: a
    hand network that also labels the hand's own body markers (those riding its wrist: IHAND,
    OHAND), which the segmentation puts in the hand's cloud as often as in the body's."""
    if stage == "body":
        return [layout.names[i] for i in layout.part_markers("body")]
    if stage == "hand":
        fingers = [layout.names[i] for i in layout.part_markers("right_hand")]
        return fingers + (hand_wrist_labels(layout) if wrist else [])
    if stage == SINGLE:
        return list(layout.names)
    return None


def hand_wrist_labels(layout: Layout) -> List[str]:
    """The right hand's own body markers (riding its wrist), in layout order."""
    return [n for n, h in zip(layout.names, wrist_hands(layout)) if h == 2]


def hand_columns(layout: Layout, label_order) -> tuple:
    """(right, left) layout indices of a hand network's outputs (its card's label order, the right
    hand's names; the mirrored left hand's are their L/R twins: the finger markers paired as
    hand_mirror_map pairs them, which refuses hands that do not pair, the wrist's by name)."""
    fingers = layout.part_markers("right_hand")
    twin = dict(zip(fingers.tolist(), layout.part_markers("left_hand")[np.argsort(hand_mirror_map(layout))].tolist()))
    twin.update({layout.index(n): layout.index("L" + n[1:]) for n in hand_wrist_labels(layout)})
    right = np.array([layout.index(n) for n in label_order], np.int64)
    return right, np.array([twin[i] for i in right.tolist()], np.int64)


# ---------------------------------------------------------------- models

def model_paths(layout_name: str, stage: str, model_dir=None):
    """(ONNX path, card path) of a stage's network. ``model_dir``: a folder (None: the shipped
    models) or a list of folders searched in order (a placement variant's, then the shipped
    ones): the first holding the stage's card, else the last."""
    dirs = [model_dir or MODEL_DIR] if model_dir is None or isinstance(model_dir, str) else list(model_dir)
    for d in dirs:
        base = os.path.join(d, f"{layout_name}_{stage}")
        if os.path.isfile(base + ".json"):
            break
    return base + ".onnx", base + ".json"


def load_model(layout: Layout, stage: str, model_dir: Optional[str] = None):
    """(model, card) for a stage: the model's ONNX path, which ``_run`` runs through
    ``onnx_sessions`` (sessions cached there). Refuses a card whose layout or label order
    differs from ``layout``."""
    onnx_path, card_path = model_paths(layout.name, stage, model_dir)
    for p in (onnx_path, card_path):
        if not os.path.isfile(p):
            raise RomoError(f"no {stage} model for layout {layout.name!r} "
                            f"(train one: python -m romo_blender train label --layout {layout.name})", p)
    with open(card_path) as f:
        card = json.load(f)
    if card.get("layout") != layout.name or card.get("markers") != list(layout.names):
        raise RomoError(f"model was trained for layout {card.get('layout')!r} with a different "
                        f"marker list; this capture uses {layout.name!r}", card_path)
    want = [stage_labels(layout, stage), stage_labels(layout, stage, wrist=True)]
    if want[0] is not None and card.get("label_order") not in want:
        raise RomoError("model label order differs from the layout's", card_path)
    open_session(onnx_path)  # opened (and checked) now, not at the first frame
    return onnx_path, card


def tracklet_defaults(layout, model_dir: Optional[str] = None):
    """The tracklet parameters chosen for a layout's shipped models: TrackletParams with
    the fields of ``models/<layout>_tracklets.json`` ("params"), where there is one.
    The features are the models', so a retrained labeller may need other thresholds;
    the file says how they were chosen."""
    from ..tracking.tracklets import TrackletParams
    name = layout.name if isinstance(layout, Layout) else load_layout(layout).name
    path = model_paths(name, "tracklets", model_dir)[1]
    if not os.path.isfile(path):
        return TrackletParams()
    try:
        with open(path) as f:
            fields = json.load(f)["params"]
        params = TrackletParams(**fields)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RomoError(f"bad tracklet defaults file ({exc})", path) from None
    params.check()
    return params


def _run(model, pts, mask):
    return run_network(model, {"points": pts.astype(np.float32), "mask": mask.astype(np.float32)})


# ---------------------------------------------------------------- per-frame labelling

@dataclass
class LabelResult:
    labels: np.ndarray  # int32 [T, P]: layout index, -1 null or absent
    confidence: np.ndarray  # float32 [T, P]: probability of the chosen label (null's if null), NaN absent
    scores: "TopScores"  # [T, P, N + 1]: Sinkhorn probabilities (each point's TOP_K labels and null); 0 absent
    features: np.ndarray  # float16 [T, P, F]: per-point network features (0 absent)
    parts: np.ndarray  # int8 [T, P]: segmentation (0 body, 1 left, 2 right), -1 absent
    heading: np.ndarray  # float32 [T, 3, 3]: the alignment rotation per frame
    per_frame: bool = True
    tracklet_ids: Optional[np.ndarray] = None  # int32 [T, P] when labelled through tracklets
    take_swaps: list = field(default_factory=list)  # tracking.take_check.TakeSwap made
    hands: bool = True  # False: the take had no finger markers, its points were all labelled as body
    placement: Optional[object] = None  # placement_variants.Choice where the layout has variants


def one_to_one(scores: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Row argmax, then each label kept only by its most probable point (others null).
    scores [B, P, N+1] (last = null) -> labels int32 [B, P], -1 null/absent."""
    B, P, N1 = scores.shape
    N = N1 - 1
    lab = scores.argmax(2)
    lab = np.where(mask, lab, N)
    p = np.take_along_axis(scores, lab[..., None], 2)[..., 0]
    p = np.where(lab < N, p, -1.0)
    best = np.full((B, N1), -1.0)
    rows = np.repeat(np.arange(B), P)
    np.maximum.at(best, (rows, lab.ravel()), p.ravel())
    keep = (lab < N) & (p >= best[np.arange(B)[:, None], lab]) & mask
    # ties (equal probabilities) keep the first point only
    lab = np.where(keep, lab, N)
    flat = lab + np.arange(B)[:, None] * N1
    _, first = np.unique(flat.ravel(), return_index=True)
    dup = np.ones(B * P, dtype=bool)
    dup[first] = False
    lab = np.where(dup.reshape(B, P) & (lab < N), N, lab)
    return np.where(lab < N, lab, -1).astype(np.int32)


def label_part(net, pts, mask, sel, mirror, cols, N, scores, feats, context=None, claim=None):
    """Run one part network and scatter its probabilities / features into the frame arrays.
    ``context`` [B, P]: extra points the network sees but does not label (not scattered).
    ``claim`` [B, P] (within ``context``): points the segmentation was unsure about; one
    becomes this part's when the network gives it a label more probable than null and than
    the label it holds so far (its rows are overwritten). Returns the claimed points [B, P]."""
    q, qm, idx = gather_part(pts, mask, sel if context is None else sel | context, mirror)
    z, f = _run(net, q, qm)
    prob = np.exp(z[:, :-1])  # drop the dustbin row
    at = np.clip(idx, 0, sel.shape[1] - 1)
    own = qm & np.take_along_axis(sel, at, 1)
    claimed = np.zeros(sel.shape, bool)
    if claim is not None:
        r, c = np.nonzero(qm & ~own & np.take_along_axis(claim, at, 1))
        # the candidates only (a few points of the batch): their best label probability so far
        held = scores[r, idx[r, c], :N].max(1, initial=0)
        win = prob[r, c, :-1].max(1, initial=0) > np.maximum(prob[r, c, -1], held)
        r, c = r[win], c[win]
        c_ok = np.zeros(qm.shape, bool)
        c_ok[r, c] = True
        scores[r, idx[r, c]] = 0
        claimed[r, idx[r, c]] = True
        own |= c_ok
    r, c = np.nonzero(own)
    dst = idx[r, c]
    scores[r[:, None], dst[:, None], np.append(cols, N)[None]] = prob[r, c]
    feats[r, dst] = f[r, c]
    return claimed


def _segment(layout, pk, mask, model_dir):
    """(parts [B, P]: 0 body, 1 left hand, 2 right hand; their probabilities [B, P, 3]) of
    frames already rotated into the canonical frame."""
    seg, _ = load_model(layout, "seg", model_dir)
    logits = _run(seg, pk, mask)[0]
    seg_p = np.exp(logits - logits.max(2, keepdims=True))
    seg_p /= seg_p.sum(2, keepdims=True)
    return logits.argmax(2), seg_p


def _all_body(mask):
    seg_p = np.zeros(mask.shape + (3,), np.float32)
    seg_p[..., 0] = 1
    return np.zeros(mask.shape, dtype=np.int64), seg_p


def _body_pass(layout, st, pts, mask, R, model_dir, hands: bool = True):
    """Segmentation and body labelling of frames rotated by R [B, 3, 3]; also the fit of
    each frame's heading: the mean matched (non-null) probability of its body points.
    ``hands`` False: no segmentation, every point is the body network's."""
    N = layout.n_markers
    pk = rotate_into(pts, mask, R)
    net, card = load_model(layout, "body", model_dir)
    unsure = (card.get("body_context") or {}).get("seg_unsure")  # body models trained so say so
    parts, seg_p = _segment(layout, pk, mask, model_dir) if "seg" in st and hands else _all_body(mask)
    F = int(card.get("architecture", {}).get("c", 64))
    scores = np.zeros(mask.shape + (N + 1,), np.float32)
    feats = np.zeros(mask.shape + (F,), np.float32)
    # body models trained with hand points at the body's edge (their card says so) also
    # see the hand points the segmentation is unsure about; the labels they give them are
    # kept aside as a fallback for when the hand labeller leaves the point null
    extra = mask & (parts != 0) & (seg_p[..., 0] > unsure) if unsure else None
    fallback = label_part(net, pk, mask, parts == 0, False, layout.part_markers("body"), N, scores, feats,
                          extra, extra)
    fb_scores = fb_feats = None  # same for every pass of a take: it depends on the card only
    if extra is not None:
        fb_scores, fb_feats = scores * fallback[..., None], feats * fallback[..., None]
        scores[fallback], feats[fallback] = 0, 0
    fit = body_fit(scores, parts, mask)
    return dict(scores=scores, feats=feats, parts=parts, seg_p=seg_p, R=R, pk=pk, fit=fit,
                fallback=fallback, fb_scores=fb_scores, fb_feats=fb_feats)


def body_fit(scores, parts, mask) -> np.ndarray:
    """[B]: how well each frame's labelling fits, the mean matched (non-null) probability of
    its body points (scores [B, P, N+1], parts [B, P], mask [B, P])."""
    body = (parts == 0) & mask
    return np.where(body, 1.0 - scores[..., -1].astype(np.float32), 0).sum(1) / np.maximum(body.sum(1), 1)


def _pad_to_min_points(points, mask):
    """Frames padded with masked rows to MIN_POINTS (kNN needs more points than neighbours)."""
    B, P = mask.shape
    if P >= MIN_POINTS:
        return points, mask
    return (np.concatenate([points, np.zeros((B, MIN_POINTS - P, 3), np.float32)], 1),
            np.concatenate([mask, np.zeros((B, MIN_POINTS - P), bool)], 1))


def single_network_frames(points, mask, layout, model_dir=None):
    """The baseline: every marker labelled by one network on the centred world cloud (no
    alignment, no segmentation), as SOMA does. Same outputs as ``label_frames``."""
    B, P = mask.shape
    points, mask = _pad_to_min_points(points, mask)
    pts, _ = centre(points.astype(np.float32), mask)
    net, _ = load_model(layout, SINGLE, model_dir)
    z, f = _run(net, pts, mask)
    scores = np.where(mask[..., None], np.exp(z[:, :-1]), 0).astype(np.float32)
    lab = scores.argmax(2)
    parts = np.where(mask & (lab < layout.n_markers), layout.part_index[np.minimum(lab, layout.n_markers - 1)], -1)
    R = np.tile(np.eye(3, dtype=np.float32), (B, 1, 1))
    return scores[:, :P], f[:, :P], parts[:, :P].astype(np.int8), R


def _aligned(net, pts, mask):
    """The alignment network's rotations [B, 3, 3] of centred frames."""
    return project_so3(_run(net, pts, mask)[0])


def align_frames(points: np.ndarray, mask: np.ndarray, layout, model_dir: Optional[str] = None) -> np.ndarray:
    """The alignment network's rotations [B, 3, 3] of frames (points [B, P, 3] world, mask [B, P]),
    centred as ``label_frames`` centres them."""
    points, mask = _pad_to_min_points(points, mask)
    pts, _ = centre(points.astype(np.float32), mask)
    return _aligned(load_model(layout, "align", model_dir)[0], pts, mask)


def default_headings(align_card: dict) -> int:
    """Heading candidates of the flip guard for an alignment model (its card): HEADINGS for
    a heading-frame model, 1 (no guard) for a root-frame one (see label_frames)."""
    return HEADINGS if align_card.get("align_target", "heading") == "heading" else 1


def label_frames(points: np.ndarray, mask: np.ndarray, layout, model_dir: Optional[str] = None,
                 headings: Optional[int] = None, retry_margin: float = RETRY_MARGIN,
                 rotations: Optional[np.ndarray] = None, hands: bool = True,
                 aligned: Optional[np.ndarray] = None):
    """Label a batch of frames: points float32 [B, P, 3] (world, metres), mask bool [B, P].
    ``rotations`` [B, 3, 3] replaces the alignment network's (and the guard's) rotations.
    ``aligned`` [B, 3, 3]: the alignment's rotations found already (``label_capture``'s key
    frames), the guard still run on them.
    ``hands`` False labels every point with the body network (a take without finger markers,
    see ``finger_markers_present``): no segmentation, no hand networks.

    ``headings`` > 1 is a guard against the alignment's front/back flips: frames whose
    body fit (mean matched probability of the body points) is more than ``retry_margin``
    below the batch's 90th-percentile fit (a well-aligned frame's, unless nearly the whole
    batch is misaligned) are labelled again with the aligned heading turned by
    multiples of 360/headings degrees, and each keeps the turn that fits best. The fit of
    a well-aligned frame depends on the model (~0.88-0.90 for the shipped ones), hence
    the relative test; frames that fit well run once, so the guard costs little on clean
    takes (a negative margin tries every turn on every frame). By default (None) the guard
    runs for heading-frame alignment models (HEADINGS turns) and not for root-frame ones:
    those estimate the full rotation and have no front/back flip to catch, and on the real
    CMU and HDM05 takes the turns only found confident wrong fits (tracklet F1 97.1 / 92.2
    with the guard, 99.5 / 95.1 without; synthetic cmu41 takes within 0.2 either way).
    Returns (scores [B, P, N+1], features [B, P, F], parts int8 [B, P], heading [B, 3, 3])."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    st = stages(layout)
    B, P = mask.shape
    N = layout.n_markers
    points, mask = _pad_to_min_points(points, mask)
    pts, _ = centre(points.astype(np.float32), mask)
    net, acard = load_model(layout, "align", model_dir)
    _, card = load_model(layout, "body", model_dir)
    if acard.get("align_target", "heading") != card.get("align_target", "heading"):
        raise RomoError(f"alignment and body models of layout {layout.name!r} use different canonical "
                        "frames (align_target in their cards); retrain or restore them together")
    if rotations is not None:
        R0 = project_so3(np.asarray(rotations, np.float32))
    else:
        R0 = _aligned(net, pts, mask) if aligned is None else np.asarray(aligned, np.float32)
    out = _body_pass(layout, st, pts, mask, R0, model_dir, hands)
    K = 1 if rotations is not None else max(1, int(default_headings(acard) if headings is None else headings))
    fit = out["fit"]
    retry = np.nonzero(fit < np.percentile(fit, 90) - retry_margin)[0] if K > 1 else np.zeros(0, int)
    if len(retry):
        turns = yaw_matrices(2 * np.pi * np.arange(1, K) / K)
        n = len(retry)
        Rk = np.einsum("bij,kjl->kbil", R0[retry], turns).reshape(len(turns) * n, 3, 3)
        alt = _body_pass(layout, st, np.tile(pts[retry], (len(turns), 1, 1)), np.tile(mask[retry], (len(turns), 1)),
                         Rk, model_dir, hands)
        fits = np.concatenate([out["fit"][retry][None], alt["fit"].reshape(len(turns), n)])
        best = fits.argmax(0)
        won = np.nonzero(best > 0)[0]
        src = (best[won] - 1) * n + won
        for k in out:
            if out[k] is not None:
                out[k][retry[won]] = alt[k][src]
    scores, feats, parts, R, pk = (out[k] for k in ("scores", "feats", "parts", "R", "pk"))
    if "hand" in st and hands:
        net, hcard = load_model(layout, "hand", model_dir)
        radius = hcard.get("hand_context_m")  # models trained with wrist context say so
        right, left = hand_columns(layout, hcard["label_order"])
        seg_p = out["seg_p"]
        for p, mirror, cols in ((1, True, left), (2, False, right)):
            if not radius:
                label_part(net, pk, mask, parts == p, mirror, cols, N, scores, feats)
                continue
            ctx = with_context(pk, mask, parts == p, parts == 0, radius) & (parts != p)
            # a context point the segmentation gave to the body while unsure may be this hand's
            # (the other hand's unsure points are left out: far ones shift the cloud's centre)
            claim = ctx & (seg_p[..., p] > SEG_UNSURE)
            claimed = label_part(net, pk, mask, parts == p, mirror, cols, N, scores, feats, ctx, claim)
            parts = np.where(claimed, p, parts)
        # a hand point the body labeller labelled and its hand leaves null becomes body
        if out["fb_scores"] is not None:
            fb = out["fallback"] & (parts > 0) & (scores[..., N] >= scores[..., :N].max(2))
            scores[fb], feats[fb] = out["fb_scores"][fb], out["fb_feats"][fb]
            parts = np.where(fb, 0, parts)
    scores[~mask] = 0
    parts = np.where(mask, parts, -1).astype(np.int8)
    return scores[:, :P], feats[:, :P], parts[:, :P], R


def compact_frames(pos: np.ndarray, vis: np.ndarray, frames: np.ndarray):
    """Frames ``frames`` of a take with their visible points first, padded to the most any of
    them has: (order [B, K]: each compact slot's column, mask [B, K], points [B, K, 3], 0 padded)."""
    m = vis[frames]
    order = np.argsort(~m, axis=1, kind="stable")[:, :int(m.sum(1).max(initial=0))]
    rows = np.arange(len(frames))[:, None]
    cm = m[rows, order]
    return order, cm, np.where(cm[..., None], pos[frames][rows, order], 0)


def probe_clouds(pos: np.ndarray, vis: np.ndarray, layout, model_dir, frames: int):
    """Up to ``frames`` frames spread over the take (pos [T, P, 3], vis [T, P]) as the networks
    see them: (points centred [B, K, 3], mask [B, K], the alignment's rotations [B, 3, 3]);
    None where no frame has a point."""
    have = np.flatnonzero(vis.any(1))
    if len(have) == 0:
        return None
    at = have[np.unique(np.linspace(0, len(have) - 1, min(frames, len(have))).astype(int))]
    _, cm, cp = compact_frames(pos, vis, at)
    cp, cm = _pad_to_min_points(cp.astype(np.float32), cm)
    pts, _ = centre(cp, cm)
    return pts, cm, _aligned(load_model(layout, "align", model_dir)[0], pts, cm)


def hand_points_per_frame(pos: np.ndarray, layout, model_dir: Optional[str] = None,
                          frames: int = FINGER_PROBE_FRAMES) -> np.ndarray:
    """[probe frames, 2]: points the segmentation gives the left and right hand in up to
    ``frames`` frames spread over the take (pos [T, P, 3], NaN absent)."""
    probe = probe_clouds(pos, np.isfinite(pos).all(2), layout, model_dir, frames)
    if probe is None:
        return np.zeros((0, 2), int)
    pts, cm, R = probe
    parts = np.where(cm, _segment(layout, rotate_into(pts, cm, R), cm, model_dir)[0], -1)
    return np.stack([(parts == 1).sum(1), (parts == 2).sum(1)], 1)


def probe_fit(pos: np.ndarray, vis: np.ndarray, layout, model_dir, hands: bool, probes=None) -> float:
    """Mean body fit (``body_fit``) of a set of networks on the take's probe frames: how well
    the take's points fit the networks of ``model_dir`` (see placement_variants). ``probes``:
    a dict of the probe clouds per alignment network, filled and reused (a variant without
    an alignment network of its own shares the shipped one's)."""
    pts, cm, R = probe_for(pos, vis, layout, model_dir, probes)
    return float(_body_pass(layout, stages(layout), pts, cm, R, model_dir, hands)["fit"].mean())


def probe_for(pos: np.ndarray, vis: np.ndarray, layout, model_dir, probes: Optional[dict] = None):
    """The probe clouds (probe_clouds) of the networks of ``model_dir``, kept in ``probes`` per
    alignment network (and read from it)."""
    from .placement_variants import PROBE_FRAMES
    probes = {} if probes is None else probes
    align = model_paths(layout.name, "align", model_dir)[0]
    if align not in probes:
        probes[align] = probe_clouds(pos, vis, layout, model_dir, PROBE_FRAMES)
    return probes[align]


def placement_networks(pos: np.ndarray, vis: np.ndarray, layout, model_dir, hands: bool, placement: str = "auto",
                       rom: bool = False):
    """(model folders to label the take with, placement_variants.Choice or None): ``placement``
    "auto" chooses a layout's placement variant by the probe fits (none: the folders as given),
    "shipped" or a variant's name forces it. ``rom``: the take is a range-of-motion take, so
    the chosen variant's ROM networks come first where it has them (the choice is the same)."""
    from dataclasses import replace

    from .placement_variants import Choice, choose, rom_folder, variant_named, variants_for, with_variant
    if placement != "auto":
        chosen = variant_named(placement, layout.name, model_dir)
        choice = Choice(chosen.name if chosen else None, {})
    else:
        found = variants_for(layout.name, model_dir)
        if not found or not vis.any():
            return model_dir, None
        probes = {}
        for v in (None, *found):  # the probe clouds first (a variant may share them), then the fits side by side
            probe_for(pos, vis, layout, with_variant(model_dir, v), probes)
        choice = choose(found, under_config(lambda v: probe_fit(pos, vis, layout, with_variant(model_dir, v),
                                                                hands, probes)))
        chosen = next((v for v in found if v.name == choice.variant), None)
    ready = rom_folder(chosen) is not None
    return with_variant(model_dir, chosen, rom), replace(choice, rom=bool(rom and ready), rom_ready=ready)


FINGERLESS_NOTE = ("no finger markers found in the take: every point was labelled by the body network "
                   "(the layout's finger markers stay empty)")


def finger_markers_present(pos: np.ndarray, layout, model_dir: Optional[str] = None) -> bool:
    """Whether a take of a layout with hand networks has finger markers: the fuller hand holds
    more than FINGERLESS_MAX_POINTS points in the median probe frame. True for layouts
    without hand networks (nothing changes for them)."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    if "hand" not in stages(layout):
        return True
    counts = hand_points_per_frame(np.asarray(pos, np.float32), layout, model_dir)
    return len(counts) == 0 or float(np.median(counts, 0).max()) > FINGERLESS_MAX_POINTS


def label_capture(capture, layout, per_frame: bool = False, model_dir: Optional[str] = None,
                  tracklet_params=None, fixes=None, chunk: int = CHUNK, progress=None,
                  headings: Optional[int] = None, retry_margin: float = RETRY_MARGIN,
                  pipeline: str = "romo", hands="auto", placement: str = "auto",
                  align_key_hz: float = KEY_RATE_HZ, rom: bool = False) -> LabelResult:
    """Label every frame of a Capture (positions [T, P, 3], NaN missing) with ``layout``.

    Deterministic (fixed models, no sampling). Frames are compacted (visible points first)
    and run ``chunk`` at a time. Labels go through tracklets (the per-point features and
    Sinkhorn scores) unless ``per_frame``, which returns the networks' per-frame labels.
    ``progress(done, total)`` is called per chunk.
    ``pipeline="single"`` runs the single-network baseline instead (evaluation only).
    ``hands``: "auto" (the take's finger markers looked for, ``finger_markers_present``),
    True (the layout's hand networks label the hands) or False (every point is the body
    network's: a body-only capture); ``result.hands`` says which ran.
    ``placement``: "auto" (a placement variant of the layout's networks where the take's points
    fit it clearly better, ``placement_networks``), "shipped" or a variant's name;
    ``result.placement`` says which labelled the take.
    ``rom``: the take is a range-of-motion take (a calibration's): a chosen placement variant's
    ROM networks label it where the variant has them (``placement_variants``).
    ``align_key_hz``: the alignment network's key frames a second (``keyed_alignment``; 0 every
    frame).
    """
    if pipeline not in PIPELINES:
        raise RomoError(f"unknown labelling pipeline {pipeline!r} (use {' or '.join(PIPELINES)})")
    if not (isinstance(hands, bool) or (isinstance(hands, str) and hands == "auto")):
        raise RomoError(f"hands must be 'auto', True or False, got {hands!r}")
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    pos = np.asarray(capture.positions, dtype=np.float32)
    T, P = pos.shape[:2]
    N = layout.n_markers
    vis = np.isfinite(pos).all(2)
    labels = np.full((T, P), -1, np.int32)
    conf = np.full((T, P), np.nan, np.float32)
    # a take's features are stored float16 and its scores as each point's most probable labels
    # (TopScores: a 10-minute take's full float32 scores would take 3.7 GB); the tracklet stage
    # computes with them in float32, batch by batch
    scores = TopScores.empty(T, P, N)
    parts = np.full((T, P), -1, np.int8)
    heading = np.tile(np.eye(3, dtype=np.float32), (T, 1, 1))
    feats = None
    if hands == "auto":
        hands = pipeline == SINGLE or finger_markers_present(pos, layout, model_dir)
    choice = None
    stride = key_stride(capture.frame_rate, align_key_hz)
    if pipeline != SINGLE:
        model_dir, choice = placement_networks(pos, vis, layout, model_dir, bool(hands), placement, rom)

    def network_rotations(frames):
        _, cm, cp = compact_frames(pos, vis, frames)
        return align_frames(cp, cm, layout, model_dir)

    def run(frames, rotations=None):
        """Label ``frames`` (compacted: visible points first); the outputs in compact order."""
        order, cm, cp = compact_frames(pos, vis, frames)
        if pipeline == SINGLE:
            return (order, cm) + single_network_frames(cp, cm, layout, model_dir)
        aligned = None if rotations is not None or stride == 1 else \
            span_rotations(frames, T, stride, network_rotations, vis.any(1))
        return (order, cm) + label_frames(cp, cm, layout, model_dir, headings, retry_margin, rotations, hands,
                                          aligned)

    def store(frames, order, cm, s, f, pt, R):
        nonlocal feats
        if feats is None:
            feats = np.zeros((T, P, f.shape[2]), np.float16)
        lab = one_to_one(s, cm)
        r, c = np.nonzero(cm)
        t, dst = frames[r], order[r, c]  # every visible point of the frames: a relabel overwrites all
        scores.put(t, dst, s[r, c])
        feats[t, dst], labels[t, dst], parts[t, dst] = f[r, c], lab[r, c], pt[r, c]
        heading[frames] = R

    def labelled(a):
        frames = np.arange(a, min(T, a + chunk))
        return frames, (run(frames) if vis[frames].any() else None)

    # chunks run side by side as the configuration says (each chunk's frames are the same
    # either way, so its labels are too); they are stored here, in order
    for frames, out in side_by_side(labelled, range(0, T, chunk)):
        if out is not None:
            store(frames, *out)
        if progress is not None:
            progress(frames[-1] + 1, T)
    if pipeline != SINGLE and feats is not None:
        # frames whose alignment jumps away from its neighbours' are labelled again with their
        # neighbourhood's median rotation, kept unless the network's fits clearly better
        suspect, median = alignment_outliers(heading, vis.any(1), capture.frame_rate)
        todo = np.flatnonzero(suspect)
        for a in range(0, len(todo), chunk):
            frames = todo[a:a + chunk]
            order, cm, s, f, pt, R = run(frames, median[frames])
            rows = np.arange(len(frames))[:, None]
            old_fit = body_fit(scores.dense(frames)[rows, order], parts[frames][rows, order], cm)
            better = body_fit(s, pt, cm) > old_fit - ALIGN_FIT_MARGIN
            if better.any():
                store(frames[better], order[better], cm[better], s[better], f[better], pt[better], R[better])
    if feats is None:
        feats = np.zeros((T, P, 1), np.float16)
    conf = _confidence(scores, labels, vis)
    result = LabelResult(labels, conf, scores, feats, parts, heading, per_frame=True, hands=bool(hands),
                         placement=choice)
    if per_frame:
        return result
    return through_tracklets(capture, result, tracklet_params or tracklet_defaults(layout, model_dir), fixes,
                             layout)


def through_tracklets(capture, result: LabelResult, tracklet_params=None, fixes=None, layout=None) -> LabelResult:
    """A per-frame result relabelled through tracklets (its features and scores), as a
    new LabelResult; the per-frame one is left as it is (evaluation compares both).
    With ``layout``, labels no point carries take the points that fit them (``absent_check``),
    neighbours that move with each other's segment are exchanged (``segment_check``) and, with
    ``take_check`` on, labels swapped for the whole take against the layout's anatomy are
    exchanged back (``take_swaps`` says what each did)."""
    from dataclasses import replace

    from ..tracking.tracklets import TrackletParams, label_tracklets
    params = tracklet_params or TrackletParams()
    pos = np.asarray(capture.positions, dtype=np.float32)
    vis = np.isfinite(pos).all(2)
    positions = np.where(vis[..., None], pos, np.nan)
    body = None if layout is None else np.array([p == "body" for p in layout.parts])
    lab, ids, tconf = label_tracklets(positions, result.features, result.scores, capture.frame_rate,
                                      params, fixes, joinable=body)
    swaps = []
    if layout is not None and params.absent_check:
        lab, moves = absent_checked(positions, lab, layout, fixes)
        swaps += moves
    if layout is not None and params.empty_fill:
        lab, fills = empty_filled(positions, lab, ids, result.scores, capture.frame_rate, layout, fixes,
                                  result.parts)
        swaps += fills
    if layout is not None and params.segment_check:
        lab, more = segment_checked(positions, lab, layout, fixes)
        swaps += more
    if layout is not None and params.take_check:
        lab, more = take_checked(positions, lab, layout, params.take_check_threshold, fixes)
        swaps += more
    return replace(result, labels=lab.astype(np.int32), tracklet_ids=ids, per_frame=False,
                   confidence=np.where(vis, tconf, np.nan).astype(np.float32), take_swaps=swaps)


def _locked_labels(fixes, labels, n_markers):
    """bool [M]: labels the artist gave or took away somewhere in the take (None: no fixes)."""
    if fixes is None:
        return None
    from ..tracking.tracklets import fixes_array
    from ..tracking.votes import FIX_NONE
    fixed = fixes_array(fixes, labels.shape, n_markers)
    has = fixed != FIX_NONE
    locked = np.zeros(n_markers, bool)
    locked[fixed[has & (fixed >= 0)]] = True
    locked[labels[has & (labels >= 0)]] = True
    return locked


def take_checked(positions, labels, layout, threshold, fixes=None):
    """(labels, swaps) after the take-level anatomy check; labels the artist fixed stay."""
    from ..tracking.segment_swaps import contradicted_swaps
    from ..tracking.take_check import apply_permutation, find_take_swaps, template_for
    locked = _locked_labels(fixes, labels, layout.n_markers)
    template = template_for(layout)
    # a pair whose labels each move with their own segment is left as it is (segment_swaps)
    # (docs/rules/2026-12-25_take_check_veto.txt: its wrong swaps of limb pairs on validation takes)
    kept = contradicted_swaps(positions, labels, layout, template.swap_pairs)
    perm, swaps = find_take_swaps(positions, labels, template, threshold, locked, kept)
    return (apply_permutation(labels, perm) if swaps else labels), swaps


def segment_checked(positions, labels, layout, fixes=None):
    """(labels, swaps) after exchanging neighbours on adjacent segments that each move with
    the other's segment for the whole take (tracking.segment_swaps); labels the artist fixed stay."""
    from ..tracking.segment_swaps import find_segment_swaps
    from ..tracking.take_check import apply_permutation
    perm, swaps = find_segment_swaps(positions, labels, layout, _locked_labels(fixes, labels, layout.n_markers))
    return (apply_permutation(labels, perm) if swaps else labels), swaps


def absent_checked(positions, labels, layout, fixes=None):
    """(labels, moves) after giving labels no point carried to the points that fit them
    (tracking.absent_labels); labels the artist fixed stay."""
    from ..tracking.absent_labels import find_absent_moves, ranges_for
    from ..tracking.take_check import apply_permutation, template_for
    locked = _locked_labels(fixes, labels, layout.n_markers)
    perm, moves = find_absent_moves(positions, labels, template_for(layout, generated=False),
                                    ranges_for(layout), locked=locked)
    return (apply_permutation(labels, perm) if moves else labels), moves


def empty_filled(positions, labels, ids, scores, frame_rate, layout, fixes=None, parts=None):
    """(labels, fills) after giving empty body labels the unlabelled tracklets that keep their
    distances (tracking.empty_labels), then contested ones to the unlabelled tracklets that move
    with their segment (tracking.contested_labels); labels the artist fixed, and samples made
    null, stay. ``parts`` the segmentation: a hand's body markers found in the hand
    (empty_labels._support)."""
    from ..tracking.absent_labels import ranges_for
    from ..tracking.contested_labels import find_contested
    from ..tracking.empty_labels import find_empty_fills
    from ..tracking.tracklets import fixes_array
    locked = _locked_labels(fixes, labels, layout.n_markers)
    keep_null = None if fixes is None else fixes_array(fixes, labels.shape, layout.n_markers) == -1
    hands, ranges = wrist_hands(layout), ranges_for(layout)
    labels, fills = find_empty_fills(positions, labels, ids, scores, ranges, frame_rate, layout.names,
                                     locked, keep_null, parts, hands)
    labels, moved = find_contested(positions, labels, ids, scores, ranges, frame_rate, layout, parts,
                                   hands, locked, keep_null)
    return labels, fills + moved


def wrist_hands(layout) -> np.ndarray:
    """int8 [M]: the hand (1 left, 2 right) whose wrist each body marker rides, else 0."""
    from ..body.skeleton import JOINT_NAMES
    wrist = {JOINT_NAMES.index("left_wrist"): 1, JOINT_NAMES.index("right_wrist"): 2}
    return np.array([wrist.get(int(j), 0) if p == "body" else 0 for j, p in zip(layout.joints, layout.parts)],
                    np.int8)


def _confidence(scores, labels, vis, frames: int = 4096):
    """float32 [T, P]: each sample's probability of its label (null's where null), NaN absent;
    ``frames`` at a time (TopScores looks each up among its kept labels)."""
    N = scores.shape[2] - 1
    T, P = labels.shape
    out = np.full((T, P), np.nan, np.float32)
    cols = np.arange(P)[None]
    for a in range(0, T, frames):
        t = np.arange(a, min(T, a + frames))[:, None]
        c = probabilities(scores, t, cols, np.where(labels[t, cols] >= 0, labels[t, cols], N))
        out[t, cols] = np.where(vis[t, cols], c, np.nan)
    return out


def label(capture, layout, **kw) -> LabelResult:
    """Alias of :func:`label_capture` (the issue's ``romo_blender.label``)."""
    return label_capture(capture, layout, **kw)
