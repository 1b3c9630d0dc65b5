"""Labelling stage: Sinkhorn, ONNX export parity, run-time inference (onnxruntime)."""

import json
import os
import shutil

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.errors import RomoError
from romo_blender.labelling import networks as L
from romo_blender.synth.takes import MotionPool, sample_frames

PROD = load_layout("production")


def _have_models(layout):
    return all(os.path.isfile(p) for s in L.stages(layout) for p in L.model_paths(layout.name, s))


needs_models = pytest.mark.skipif(not _have_models(PROD), reason="models/production_*.onnx not trained yet")


def _frames(n=12, seed=3, noise="grab"):
    return sample_frames(PROD, n, np.random.default_rng(seed), noise=noise)


# ---------------------------------------------------------------- torch side (skipped without torch)

def test_sinkhorn_rows_cols_and_dustbins():
    torch = pytest.importorskip("torch")
    from romo_blender.training.nets import NEG, log_sinkhorn
    g = torch.Generator().manual_seed(0)
    B, P, N = 2, 7, 5
    s = torch.randn(B, P, N, generator=g) * 3
    s[0, 6] = -30.0  # a point that matches nothing: goes to the null column
    s[0, :, 4] = -30.0  # a label no point matches: goes to the dustbin row
    mask = torch.ones(B, P)
    mask[1, 5:] = 0  # padding
    z = log_sinkhorn(s, torch.tensor(0.0).reshape(1, 1, 1), mask, iters=200)
    p = z.exp()
    real = mask > 0.5
    assert torch.allclose(p[:, :P].sum(2)[real], torch.ones(int(real.sum())), atol=1e-5)  # rows incl. null
    assert torch.allclose(p[:, :, :N].sum(1), torch.ones(B, N), atol=1e-4)  # columns incl. dustbin row
    assert p[0, 6, N] > 0.99 and p[0, P, 4] > 0.99
    assert torch.all(z[1, 5:P] <= NEG / 2)  # padded rows stay empty
    # mass conservation: labels left to the dustbin row = point mass sent to the null column
    assert abs(float(p[1, P, :N].sum()) - float(p[1, :5, N].sum())) < 1e-3


def test_softmax_sinkhorn_is_log_sinkhorn():
    """The ONNX models' Sinkhorn (log-softmaxes) gives the training one's matrix: random,
    confident (+-40), hopeless and padded rows, any iteration count."""
    torch = pytest.importorskip("torch")
    from romo_blender.training.nets import NEG, log_sinkhorn, softmax_sinkhorn
    g = torch.Generator().manual_seed(1)
    B, P, N = 3, 9, 6
    s = torch.randn(B, P, N, generator=g) * 4
    s[0, 2] = 40.0 * (torch.arange(N) == 3)  # very confident point
    s[0, 5] = -45.0  # matches nothing
    s[2, :, 1] = 38.0  # every point claims one label
    mask = torch.ones(B, P)
    mask[1, 6:] = 0
    null = torch.tensor(-4.5).reshape(1, 1, 1)
    for iters in (1, 3, 10):
        a, b = log_sinkhorn(s, null, mask, iters), softmax_sinkhorn(s, null, mask, iters)
        live = a > NEG / 2
        assert torch.equal(live, b > NEG / 2)
        assert float((a - b)[live].abs().max()) < 2e-4, iters
    z = softmax_sinkhorn(s, null, mask, 200).exp()
    real = mask > 0.5
    assert torch.allclose(z[:, :P].sum(2)[real], torch.ones(int(real.sum())), atol=1e-5)


def test_onnx_export_matches_torch(tmp_path):
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import onnxruntime as ort
    from romo_blender.training.label import export_onnx
    from romo_blender.training.nets import LabelNet
    torch.manual_seed(0)
    model = LabelNet(10, c=32, layers=4, heads=4, k=6, iters=10).eval()
    path = str(tmp_path / "m.onnx")
    export_onnx("hand", model, path)
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(1)
    for B, P in ((3, 12), (5, 31)):  # dynamic batch and point count
        pts = (rng.standard_normal((B, P, 3)) * 0.05).astype(np.float32)
        mask = np.ones((B, P), np.float32)
        mask[0, 9:] = 0
        pts[mask == 0] = 0
        z, f = sess.run(None, {"points": pts, "mask": mask})
        with torch.no_grad():
            tz, tf = model(torch.from_numpy(pts), torch.from_numpy(mask))
        real = mask > 0.5
        # a kNN near-tie (float rounding of the distance) can flip one point's neighbour
        # in a random-init net, which attention then spreads over its frame: most frames
        # agree tightly, none by much
        for got, want in ((z[:, :P], tz.numpy()[:, :P]), (f, tf.numpy())):
            d = np.where(real[..., None], np.abs(got - want), 0).max((1, 2))
            assert np.mean(d < 1e-4) >= 0.5 and d.max() < 0.05


def _edgeconv_reference(layer, x, mask):
    """LocalAggregation as written in the paper: mlp([h_i, h_j - h_i]) on every edge,
    padded neighbours masked out of the max, zero where a point has no real neighbour."""
    import torch
    from romo_blender.training.nets import NEG
    B, P, C = x.shape
    h = layer.norm(x)
    sq = (h * h).sum(-1)
    d = sq[:, :, None] + sq[:, None, :] - 2.0 * h @ h.transpose(1, 2)
    d = d + (1.0 - mask)[:, None, :] * 1e6 + torch.eye(P)[None] * 1e5
    idx = torch.topk(-d, layer.k, dim=-1).indices
    nb = torch.stack([h[b][idx[b]] for b in range(B)])
    nmask = torch.stack([mask[b][idx[b]] for b in range(B)])[..., None]
    ctr = h[:, :, None].expand(-1, -1, layer.k, -1)
    e = layer.mlp(torch.cat([ctr, nb - ctr], -1)) + (1.0 - nmask) * NEG
    y = e.max(2).values
    return x + torch.where(y < NEG / 2, torch.zeros_like(y), y)


def test_local_aggregation_matches_the_edge_formula():
    torch = pytest.importorskip("torch")
    from romo_blender.training.nets import LocalAggregation
    torch.manual_seed(2)
    layer = LocalAggregation(16, 4).eval()
    x = torch.randn(3, 9, 16)
    mask = torch.ones(3, 9)
    mask[1, 6:] = 0  # padding
    mask[2, 3:] = 0  # fewer real points than neighbours
    with torch.no_grad():
        got, want = layer(x, mask), _edgeconv_reference(layer, x, mask)
    real = mask > 0.5
    torch.testing.assert_close(got[real], want[real], atol=1e-5, rtol=1e-5)


def test_training_batches_repeat_with_their_pool_and_bad_flags_are_refused():
    pytest.importorskip("torch")
    from romo_blender.cli import main
    from romo_blender.training.label import make_batch
    batch = lambda: make_batch(PROD, "hand", np.random.default_rng(4), 16, "grab",
                               pool=MotionPool(np.random.default_rng(5), size=256))
    a, b = batch(), batch()  # how every run of a stage gets the same validation frames
    np.testing.assert_array_equal(a["pts"], b["pts"])
    np.testing.assert_array_equal(a["target"], b["target"])
    assert main(["train", "label", "--stages", "seg", "--no-local", "--minutes", "0"]) == 2
    for flag, bad in (("--yaw-noise", "5,20"), ("--body-context", "0.08,1.5"), ("--body-context", "x,0.3"),
                      ("--acro", "1.5"), ("--size", "30,2"), ("--size", "32"), ("--size", "32,0"),
                      ("--rom-share", "1"), ("--val-rom-share", "-0.2"), ("--placement-share", "2")):
        assert main(["train", "label", "--stages", "body", flag, bad, "--minutes", "0"]) == 2
    assert main(["train", "label", "--stages", "align", "--size", "32,2", "--init-from", "production",
                 "--minutes", "0"]) == 2  # another size cannot start from the shipped weights
    from romo_blender.training.label import build
    net, cfg = build("align", PROD, size=(32, 2))
    assert (cfg["c"], cfg["layers"]) == (32, 2) and len(net.backbone.blocks) == 2
    # body clouds gain hand points at their edge, to be left unlabelled (null targets)
    kw = dict(pool=MotionPool(np.random.default_rng(5), size=256))
    plain = make_batch(PROD, "body", np.random.default_rng(4), 16, "production", **kw)
    kw = dict(pool=MotionPool(np.random.default_rng(5), size=256))
    edge = make_batch(PROD, "body", np.random.default_rng(4), 16, "production", body_context=(0.08, 1.0), **kw)
    assert edge["mask"].sum() > plain["mask"].sum()
    assert (edge["target"] == -1).sum() - (plain["target"] == -1).sum() == edge["mask"].sum() - plain["mask"].sum()


# ---------------------------------------------------------------- numpy / onnxruntime side

def test_one_to_one_keeps_best_point():
    s = np.zeros((1, 3, 3), np.float32)  # 2 labels + null
    s[0, 0] = [0.6, 0.1, 0.3]
    s[0, 1] = [0.9, 0.05, 0.05]
    s[0, 2] = [0.1, 0.1, 0.8]
    lab = L.one_to_one(s, np.ones((1, 3), bool))
    assert lab.tolist() == [[-1, 0, -1]]


def test_project_so3_and_heading():
    rng = np.random.default_rng(0)
    yaw = rng.uniform(-np.pi, np.pi, 8)
    R = L.yaw_matrices(yaw)
    noisy = R + rng.standard_normal(R.shape).astype(np.float32) * 0.05
    Q = L.project_so3(noisy)
    np.testing.assert_allclose(Q @ Q.transpose(0, 2, 1), np.tile(np.eye(3), (8, 1, 1)), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(Q), 1, atol=1e-5)
    np.testing.assert_allclose(L.heading_matrix(R), R, atol=1e-5)


@needs_models
def test_label_frames_padding_and_order_invariant():
    fb = _frames()
    s1, f1, _, _ = L.label_frames(fb.points, fb.mask, PROD)
    B, P = fb.mask.shape
    pad_pts = np.concatenate([fb.points, np.zeros((B, 9, 3), np.float32)], 1)
    pad_mask = np.concatenate([fb.mask, np.zeros((B, 9), bool)], 1)
    s2, f2, _, _ = L.label_frames(pad_pts, pad_mask, PROD)
    np.testing.assert_allclose(s2[:, :P][fb.mask], s1[fb.mask], atol=1e-4)
    np.testing.assert_allclose(f2[:, :P][fb.mask], f1[fb.mask], atol=1e-4)
    perm = np.random.default_rng(0).permutation(P)
    s3, _, _, _ = L.label_frames(fb.points[:, perm], fb.mask[:, perm], PROD)
    lab1 = L.one_to_one(s1, fb.mask)
    lab3 = L.one_to_one(s3, fb.mask[:, perm])
    assert np.mean(lab3[fb.mask[:, perm]] == lab1[:, perm][fb.mask[:, perm]]) > 0.999


@needs_models
def test_label_capture_deterministic_and_shapes():
    from romo_blender.synth.takes import generate_take
    take = generate_take(PROD, n_frames=24, seed=8, noise="production")
    a = L.label_capture(take.capture, PROD, per_frame=True, chunk=10)
    b = L.label_capture(take.capture, PROD, per_frame=True, chunk=24)
    T, P = take.capture.positions.shape[:2]
    assert a.labels.shape == (T, P) and a.scores.shape == (T, P, PROD.n_markers + 1)
    assert a.features.shape[:2] == (T, P) and a.confidence.shape == (T, P)
    np.testing.assert_array_equal(a.labels, b.labels)
    # scores are kept as float16 (labelling.half): two chunkings may round a probability near 1
    # to neighbouring halves (2 ** -11 apart) where the CPU's kernels sum in another order (AMD EPYC)
    np.testing.assert_allclose(a.scores.array(), b.scores.array(), atol=2.0 ** -11)
    for t in range(T):  # one point per label
        lab = a.labels[t][a.labels[t] >= 0]
        assert len(lab) == len(set(lab.tolist()))
    absent = ~np.isfinite(take.capture.positions).all(2)
    assert np.all(a.labels[absent] == -1) and np.all(np.isnan(a.confidence[absent]))
    truth = take.truth["point_marker"]
    present = truth >= 0
    assert np.mean(a.labels[present] == truth[present]) > 0.6  # sanity only; eval label measures


@needs_models
def test_package_label_entry_point_uses_tracklets():
    import romo_blender
    from romo_blender.synth.takes import generate_take
    take = generate_take(PROD, n_frames=12, seed=9, noise="production")
    r = romo_blender.label(take.capture, PROD)
    assert not r.per_frame and r.tracklet_ids is not None
    assert romo_blender.label(take.capture, PROD, per_frame=True).per_frame


def test_hand_context_is_seen_but_not_labelled():
    pts = np.zeros((1, 6, 3), np.float32)
    pts[0, :3, 0] = [0.50, 0.52, 0.54]  # a hand
    pts[0, 3] = [0.42, 0, 0]  # a wrist marker next to it
    pts[0, 4] = [0.0, 0, 0]  # the body far away
    mask = np.array([[1, 1, 1, 1, 1, 0]], bool)
    hand = np.array([[1, 1, 1, 0, 0, 0]], bool)
    body = ~hand
    ctx = L.with_context(pts, mask, hand, body, 0.15) & ~hand
    assert ctx[0].tolist() == [False, False, False, True, False, False]

    class Session:  # stands in for onnxruntime: every point gets label 0, feature = its x
        def run(self, _, feeds):
            q = feeds["points"]
            B, Q = q.shape[:2]
            z = np.full((B, Q + 1, 3), -30.0, np.float32)
            z[:, :Q, 0] = 0.0
            return z, np.repeat(q[..., :1], 4, 2)

    N = 2
    scores, feats = np.zeros((1, 6, N + 1), np.float32), np.zeros((1, 6, 4), np.float32)
    L.label_part(Session(), pts, mask, hand, False, np.array([0, 1]), N, scores, feats, ctx)
    assert scores[0, :3, 0].tolist() == [1.0, 1.0, 1.0]  # the hand's points are scored
    assert not scores[0, 3:].any() and not feats[0, 3:].any()  # the context point is not



def test_unsure_context_points_are_claimed_only_when_labelled_better():
    """A point the segmentation was unsure about (a body marker on the hand, say) joins the
    part's cloud; the part takes it only if it labels it more probably than null and than
    the label the point already holds from another part's network."""
    pts = np.zeros((1, 5, 3), np.float32)
    pts[0, :, 0] = [0.50, 0.52, 0.54, 0.46, 0.44]
    mask = np.ones((1, 5), bool)
    own = np.array([[1, 1, 1, 0, 0]], bool)
    ctx = ~own
    probs = {0.46: (0.7, 0.3), 0.44: (0.2, 0.8)}  # point 3 looks labelled, point 4 null

    class Session:  # label 0 for the part's points; context points per ``probs`` (label 1, null)
        def run(self, _, feeds):
            q = feeds["points"]
            B, Q = q.shape[:2]
            z = np.full((B, Q + 1, 3), -30.0, np.float32)
            z[:, :Q, 0] = 0.0
            for j in range(Q):
                for x, (p1, pn) in probs.items():
                    if abs(q[0, j, 0] - (x - np.median(pts[0, :, 0]))) < 1e-4:
                        z[0, j] = [-30.0, np.log(p1), np.log(pn)]
            return z, np.zeros((B, Q, 4), np.float32)

    N = 3
    for held, want in ((0.0, [True, False]), (0.9, [False, False])):
        scores = np.zeros((1, 5, N + 1), np.float32)
        scores[0, 3, 2] = held  # what another part's network gave point 3
        feats = np.zeros((1, 5, 4), np.float32)
        claimed = L.label_part(Session(), pts, mask, own, False, np.array([0, 1]), N, scores, feats, ctx, ctx)
        assert claimed[0, 3:].tolist() == want
        assert scores[0, 3, 1] == (pytest.approx(0.7) if want[0] else 0.0)
        assert scores[0, 3, 2] == pytest.approx(0.0 if want[0] else held)  # a claimed point's old row is cleared
        assert not scores[0, 4].any()


@needs_models
def test_heading_guard_only_reruns_poor_frames():
    fb = _frames(n=24, noise="production")
    fit = lambda s, parts: np.where(parts == 0, 1 - s[..., -1], 0).sum(1) / np.maximum((parts == 0).sum(1), 1)
    s1, _, p1, R1 = L.label_frames(fb.points, fb.mask, PROD, headings=1)
    sg, _, pg, Rg = L.label_frames(fb.points, fb.mask, PROD)  # default guard
    sa, _, pa, Ra = L.label_frames(fb.points, fb.mask, PROD, retry_margin=-1.0)  # every turn, every frame
    assert np.all(fit(sg, pg) >= fit(s1, p1) - 1e-6)  # a retry only ever replaces a worse fit
    assert np.all(fit(sa, pa) >= fit(sg, pg) - 1e-6)
    # turns are multiples of 90 degrees about +Z from the aligned heading
    rel = np.einsum("bji,bjk->bik", R1, Ra)
    ang = np.degrees(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])) % 90
    assert np.all(np.minimum(ang, 90 - ang) < 1e-3)
    with pytest.raises(RomoError, match="pipeline"):
        L.label_capture(_take_capture(), PROD, pipeline="soma")
    # root-frame alignment models (cmu41) estimate the full rotation: no guard by default
    cmu = load_layout("cmu41")
    fb = sample_frames(cmu, 24, np.random.default_rng(3), noise="grab", pool=MotionPool(np.random.default_rng(4), size=256))
    _, acard = L.load_model(cmu, "align")
    assert acard["align_target"] == "root"
    np.testing.assert_array_equal(L.label_frames(fb.points, fb.mask, cmu)[0],
                                  L.label_frames(fb.points, fb.mask, cmu, headings=1)[0])


def _take_capture():
    from romo_blender.synth.takes import generate_take
    return generate_take(PROD, n_frames=8, seed=8).capture


@needs_models
def test_eval_label_rows_and_sweep_from_one_network_pass():
    import argparse
    from romo_blender.dev.evaluation import label as ev_label, sweep
    p = argparse.ArgumentParser()
    ev_label.add_arguments(p)
    rows = ev_label.run(p.parse_args(["--synth", "--seeds", "1000", "--frames", "60", "--compare"]))["rows"]
    assert set(rows) == {"per_frame", "positions_only", "tracklets", "tracklets_no_rigid", "tracklets_take_check",
                         "per_frame_rigid"}
    assert all(0 <= r["body_f1"] <= 100 and 0 <= r["hand_f1"] <= 100 for r in rows.values())
    p = argparse.ArgumentParser()
    sweep.add_arguments(p)
    out = sweep.run(p.parse_args(["--seeds", "2000", "--frames", "60", "--noise", "grab", "--lambda-fet", "0,0.2",
                                  "--th-pos", "0.08", "--th-fet", "0.3", "--q", "1", "--window", "4"]))
    assert out["grid_points"] == 2 and out["current_defaults"] is not None
    assert out["best"]["objective"] >= out["current_defaults"]["objective"]
    with pytest.raises(RomoError, match="--window"):
        sweep.run(p.parse_args(["--window", "four"]))


def test_duplicate_points_scored_strictly_and_as_one():
    from romo_blender.dev.evaluation.label import as_one, coincident_alias
    pos = np.array([[[0, 0, 0], [1, 0, 0], [0, 0, 0], [5, 5, 5]]] * 2, np.float64)  # point 2 duplicates point 0
    truth = np.array([[0, 1, -1, -1]] * 2)
    alias = coincident_alias(pos, truth)
    assert alias.tolist() == [[-1, -1, 0, -1]] * 2  # the far unlabelled point is a ghost, not an alias
    pred = np.array([[-1, 1, 0, -1], [0, 1, -1, -1]])  # frame 0: the duplicate took the label
    assert as_one(truth, alias, pred).tolist() == [[0, 1, -1, -1], [0, 1, -1, -1]]
    assert pred[0].tolist() == [-1, 1, 0, -1]  # the strict prediction is left as it was


@needs_models
def test_layout_mismatch_refused(tmp_path):
    cmu = load_layout("cmu41")
    onnx_p, card_p = L.model_paths("production", "align")
    shutil.copy(onnx_p, tmp_path / "cmu41_align.onnx")
    shutil.copy(card_p, tmp_path / "cmu41_align.json")  # card still says production
    with pytest.raises(RomoError, match="layout"):
        L.load_model(cmu, "align", str(tmp_path))
    onnx_p, card_p = L.model_paths("production", "body")
    shutil.copy(onnx_p, tmp_path / "production_body.onnx")
    card = json.load(open(card_p))
    card["label_order"] = card["label_order"][::-1]
    json.dump(card, open(tmp_path / "production_body.json", "w"))
    with pytest.raises(RomoError, match="label order"):
        L.load_model(PROD, "body", str(tmp_path))
    with pytest.raises(RomoError, match="no seg model"):
        L.load_model(PROD, "seg", str(tmp_path))


@pytest.mark.parametrize("name", ["pig", "frontwaist"])
def test_shipped_models_of_the_layouts_made_by_train_layout_label_their_takes(name):
    """Their cards match their layouts (label order, stages) and the set labels a take of it."""
    from romo_blender.body.layouts import available_layouts
    from romo_blender.synth.takes import generate_take
    assert name in available_layouts()
    layout = load_layout(name)
    take = generate_take(layout, n_frames=120, seed=2001, noise="production")  # a validation seed
    r = L.label_capture(take.capture, layout, tracklet_params=L.tracklet_defaults(layout.name))
    truth = take.truth["point_marker"]
    present = truth >= 0
    assert np.mean(r.labels[present] == truth[present]) > 0.95


def test_a_hand_marker_the_segmentation_puts_in_the_hand_keeps_its_label():
    # The production hand networks label the hand's own body markers (IHAND / OHAND, card label
    # order): where the segmentation puts one in a hand, the finger networks alone left it null
    from romo_blender.labelling.placement_variants import variants_for
    from romo_blender.synth.takes import generate_take
    hands = L.wrist_hands(PROD)
    for folder in [None] + [[v.folder, L.MODEL_DIR] for v in variants_for("production")]:
        _, card = L.load_model(PROD, "hand", folder)
        assert card["label_order"][-2:] == ["RIHAND", "ROHAND"]
    hit = seen = 0
    for seed in (2006, 2011):
        take = generate_take(PROD, n_frames=120, seed=seed, noise="grab")
        res = L.label_capture(take.capture, PROD, per_frame=True, placement="shipped")
        truth = np.asarray(take.truth["point_marker"])
        own = (truth >= 0) & (hands[np.maximum(truth, 0)] > 0)  # IHAND / OHAND points
        in_hand = own & (res.parts == hands[np.maximum(truth, 0)])
        seen += in_hand.sum()
        hit += (res.labels[in_hand] == truth[in_hand]).sum()
    assert seen > 20, "the segmentation put no hand marker in its hand: no test"
    assert hit >= 0.8 * seen, f"{hit} of {seen} hand markers in the hand labelled"
