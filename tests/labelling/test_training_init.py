"""train label --init-from: a network starts from the shipped ONNX model's exact weights."""

import numpy as np
import pytest

from romo_blender.errors import RomoError


@pytest.mark.parametrize("layout,stage", [("cmu41", "body"), ("production", "seg")])
def test_network_from_shipped_onnx_reproduces_it(layout, stage):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from romo_blender.body.layouts import load_layout
    from romo_blender.training.label import build, start_from_onnx
    model, _ = build(stage, load_layout(layout))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    info = start_from_onnx(model, load_layout(layout), stage, layout)  # checks the outputs itself
    assert info["model"].endswith(f"{layout}_{stage}.onnx") and info["minutes"] > 0
    changed = [k for k, v in model.state_dict().items() if not np.allclose(v.numpy(), before[k].numpy())]
    assert len(changed) == len(before)  # every parameter came from the file, none kept its random start


def test_a_model_of_another_network_is_refused(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import shutil

    from romo_blender.body.layouts import load_layout
    from romo_blender.constants import MODEL_DIR
    from romo_blender.training.label import build, start_from_onnx
    # the alignment network's file where the body labeller's should be
    shutil.copy(f"{MODEL_DIR}/cmu41_align.onnx", tmp_path / "cmu41_body.onnx")
    model, _ = build("body", load_layout("cmu41"))
    with pytest.raises(RomoError, match="does not fit this network"):
        start_from_onnx(model, load_layout("cmu41"), "body", str(tmp_path))
    (tmp_path / "cmu41_body.onnx").write_bytes(b"not onnx")
    with pytest.raises(RomoError, match="cannot read the ONNX model"):
        start_from_onnx(model, load_layout("cmu41"), "body", str(tmp_path))


def test_a_hand_network_given_its_wrist_labels_keeps_every_finger_head():
    # --hand-wrist-labels: the hand network also labels IHAND / OHAND; started from a hand network
    # with the other label set, the backbone and every shared label's head row come from the file
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from romo_blender.body.layouts import load_layout
    from romo_blender.labelling.networks import stage_labels
    from romo_blender.training.label import build, start_from_onnx
    layout = load_layout("production")
    nets = {}
    for wrist in (False, True):
        nets[wrist], _ = build("hand", layout, wrist=wrist)
        start_from_onnx(nets[wrist], layout, "hand", "production", wrist=wrist)
    plain, full = (stage_labels(layout, "hand", w) for w in (False, True))
    assert full == plain + ["RIHAND", "ROHAND"]
    a, b = nets[False].state_dict(), nets[True].state_dict()
    assert b["head.weight"].shape[0] == len(full) and a["head.weight"].shape[0] == len(plain)
    assert np.allclose(a["head.weight"].numpy(), b["head.weight"].numpy()[:len(plain)])
    for k in a:
        if not k.startswith("head."):
            assert np.allclose(a[k].numpy(), b[k].numpy()), k


def test_the_hand_batch_labels_the_wrist_markers_only_when_asked():
    pytest.importorskip("torch")
    from romo_blender.body.layouts import load_layout
    from romo_blender.training.label import make_batch
    layout = load_layout("production")
    got = {}
    for wrist in (False, True):
        b = make_batch(layout, "hand", np.random.default_rng(3), 16, noise="production", wrist=wrist)
        got[wrist] = np.unique(b["target"][b["mask"]])
    assert got[False].max() == 9 and {10, 11} <= set(got[True].tolist())
    assert set(got[False].tolist()) - {-1} <= set(got[True].tolist())


def test_another_layouts_hand_network_starts_from_one_with_wrist_labels():
    # train layout --from production: the shipped production hand network labels IHAND / OHAND too;
    # a new layout's hand network without them takes its finger heads (and its backbone) all the same
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from romo_blender.body.layouts import load_layout
    from romo_blender.training.label import build, start_from_onnx
    layout = load_layout("frontwaist")
    model, _ = build("hand", layout)
    info = start_from_onnx(model, layout, "hand", "production")
    assert info["layout"] == "production" and model.state_dict()["head.weight"].shape[0] == 10
