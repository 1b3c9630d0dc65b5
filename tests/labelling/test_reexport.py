"""train reexport: a LabelNet file in the logsumexp graph becomes the log-softmax graph,
same weights, same outputs; the shipped labellers are all in the new graph."""

import glob
import json
import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from romo_blender.constants import MODEL_DIR  # noqa: E402
from romo_blender.training import nets  # noqa: E402
from romo_blender.training.label import export_onnx  # noqa: E402
from romo_blender.training.reexport import _probes, largest_difference, reexport_label_nets  # noqa: E402


def _ops(path):
    return {n.op_type for n in onnx.load(path).graph.node}


def test_reexport_turns_the_logsumexp_graph_into_log_softmaxes(tmp_path, monkeypatch):
    torch.manual_seed(0)
    model = nets.LabelNet(9, c=32, layers=4, heads=4, k=6, iters=10)
    with torch.no_grad():  # as after training: no two norms alike (the exporter shares equal initialisers)
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    path = str(tmp_path / "toy_body.onnx")
    with monkeypatch.context() as m:  # the graph the models had before 2026-12-23
        m.setattr(nets, "softmax_sinkhorn", nets.log_sinkhorn)
        export_onnx("body", model, path)
    before = str(tmp_path / "before.onnx")
    os.link(path, before)
    assert "ReduceLogSumExp" in _ops(path)
    card = {"stage": "body", "label_order": [f"M{i}" for i in range(9)], "architecture": {
        "type": "LabelNet", "c": 32, "layers": 4, "heads": 4, "k": 6, "iters": 10,
        "blocks": "alternating self-attention / local aggregation (kNN in feature space)"}}
    (tmp_path / "toy_body.json").write_text(json.dumps(card))
    (tmp_path / "before.json").write_text(json.dumps({"architecture": {"type": "AlignNet"}}))  # not a labeller
    done = reexport_label_nets(str(tmp_path))
    assert [n for n, _ in done] == ["toy_body"] and done[0][1] < 1e-4
    assert "ReduceLogSumExp" not in _ops(path)
    assert largest_difference(path, before, _probes()) < 1e-4
    written = json.loads((tmp_path / "toy_body.json").read_text())
    assert written["onnx_bytes"] == os.path.getsize(path) and "log-softmax" in written["reexported"]["why"]


def test_shipped_labellers_run_log_softmaxes():
    cards = [c for c in glob.glob(os.path.join(MODEL_DIR, "*.json"))
             if json.load(open(c)).get("architecture", {}).get("type") == "LabelNet"]
    if not cards:
        pytest.skip("no shipped labelling models")
    for card in cards:
        assert "ReduceLogSumExp" not in _ops(card[:-len(".json")] + ".onnx"), card
    # and the new graph is what training exports (eval mode traces softmax_sinkhorn)
    model = nets.LabelNet(5, c=16, layers=2, heads=2, k=3, iters=4).eval()
    x, mask = torch.randn(2, 8, 3), torch.ones(2, 8)
    with torch.no_grad():
        got = model(x, mask)[0]
    model.train()
    with torch.no_grad():
        want = model(x, mask)[0]
    assert np.allclose(got.numpy(), want.numpy(), atol=1e-4)
