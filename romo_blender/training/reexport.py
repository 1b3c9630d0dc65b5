"""``train reexport``: a folder's labelling networks exported again from their own weights.

The graph a network is exported with can change while its weights stay (2026-12-23: the
Sinkhorn normalisation traced as log-softmaxes, not logsumexps: nets.softmax_sinkhorn).
Each LabelNet model is loaded into torch (onnx_init checks the loaded network reproduces
the file), exported with today's graph, and kept only if the new file's outputs equal the
old one's to TOLERANCE on probe clouds; its card records the re-export, the training
record stays as it was.
"""

import datetime
import json
import os
import tempfile

import numpy as np

from ..errors import RomoError

TOLERANCE = 1e-3  # largest output difference (log-probabilities, features) a re-export may show


def _probes():
    """Clouds of three sizes, one batch with padding: (points, mask) pairs as the labeller feeds them."""
    rng = np.random.default_rng(7)
    out = []
    for p in (12, 40, 90):
        mask = np.ones((4, p), np.float32)
        mask[1, p * 2 // 3:] = 0
        out.append(((rng.normal(size=(4, p, 3)) * 0.3).astype(np.float32), mask))
    return out


def largest_difference(path_a, path_b, probes) -> float:
    """Largest difference between two ONNX models' outputs on ``probes`` (live entries only:
    padded rows hold NEG in both)."""
    import onnxruntime as ort
    a, b = (ort.InferenceSession(p, providers=["CPUExecutionProvider"]) for p in (path_a, path_b))
    worst = 0.0
    for pts, mask in probes:
        feeds = {"points": pts, "mask": mask}
        for x, y in zip(a.run(None, feeds), b.run(None, feeds)):
            live = x > -1e3
            worst = max(worst, float(np.max(np.abs(x - y)[live])) if live.any() else 0.0)
    return worst


def reexport_label_nets(folder: str) -> list:
    """Re-export every LabelNet model of ``folder`` in place; [(file, largest difference)].
    A model whose re-export differs by more than TOLERANCE is left untouched (RomoError)."""
    import torch
    from .label import export_onnx
    from .nets import LabelNet
    from .onnx_init import load_onnx_weights
    done = []
    probes = _probes()
    for name in sorted(os.listdir(folder)):
        card_path = os.path.join(folder, name)
        onnx_path = card_path[:-len(".json")] + ".onnx"
        if not name.endswith(".json") or not os.path.isfile(onnx_path):
            continue
        with open(card_path) as fh:
            card = json.load(fh)
        arch = card.get("architecture", {})
        if arch.get("type") != "LabelNet":
            continue
        model = LabelNet(len(card["label_order"]), c=arch["c"], layers=arch["layers"], heads=arch["heads"],
                         k=arch["k"], iters=arch["iters"], local="local aggregation" in arch.get("blocks", ""))
        load_onnx_weights(model, onnx_path, probes[1])
        fd, tmp = tempfile.mkstemp(suffix=".onnx", dir=folder)
        os.close(fd)
        try:
            with torch.no_grad():
                export_onnx(card["stage"], model, tmp)
            worst = largest_difference(onnx_path, tmp, probes)
            if not worst <= TOLERANCE:
                raise RomoError(f"re-exported network differs from the file by {worst:.3g}", onnx_path)
            os.replace(tmp, onnx_path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        card["onnx_bytes"] = os.path.getsize(onnx_path)
        card["reexported"] = {
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "why": "same weights, Sinkhorn traced as log-softmaxes (training.nets.softmax_sinkhorn)",
            "largest_output_difference": worst,
        }
        with open(card_path, "w") as fh:
            json.dump(card, fh, indent=1)
        done.append((name[:-len(".json")], worst))
    return done
