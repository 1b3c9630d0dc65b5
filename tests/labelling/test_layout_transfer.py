"""train ... --from LAYOUT: a new marker set's networks start from another layout's."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.errors import RomoError
from romo_blender.training import layout_transfer as T


def test_plug_in_gait_shares_cmu41_markers_by_name_and_by_place():
    m = T.marker_map(load_layout("pig"), load_layout("cmu41"))
    assert m["LKNE"] == ("LKNE", "same name")
    assert m["LASI"][0] == "LFWT" and m["RPSI"][0] == "RBWT" and m["RBAK"][0] == "RBAC"
    # the shank marker sits 5+ cm from cmu41's LSHN: a moved marker, a new head
    assert "LTIB" not in m and "RTIB" not in m
    assert len({s for s, _ in m.values()}) == len(m)  # one source marker per new marker


def test_label_heads_follow_the_markers_and_the_rest_is_copied():
    src = {"head.weight": np.arange(6.0).reshape(3, 2), "head.bias": np.array([10.0, 11.0, 12.0]),
           "backbone.w": np.ones(4)}
    dst = {"head.weight": np.full((2, 2), -1.0), "head.bias": np.full(2, -1.0), "backbone.w": np.zeros(4)}
    mapping = {"X": ("C", "same name")}
    out = T.label_state(src, dst, ["A", "B", "C"], ["Y", "X"], mapping)
    assert out["head.weight"].tolist() == [[-1.0, -1.0], [4.0, 5.0]]  # Y new, X <- C
    assert out["head.bias"].tolist() == [-1.0, 12.0] and out["backbone.w"].tolist() == [1.0] * 4
    with pytest.raises(RomoError, match="backbone.w"):
        T.label_state(src, {**dst, "backbone.w": np.zeros(5)}, ["A", "B", "C"], ["Y", "X"], mapping)


def test_solver_input_columns_follow_the_markers_and_new_ones_start_at_zero():
    n_src, width = 3, 2
    w = np.arange(width * 4 * n_src, dtype=float).reshape(width, 4 * n_src)
    src = {"inp.weight": w, "x_mean": np.arange(9.0).reshape(3, 3), "head.bias": np.ones(2)}
    dst = {"inp.weight": np.full((width, 8), 7.0), "x_mean": np.full((2, 3), -5.0), "head.bias": np.zeros(2)}
    out = T.solver_state(src, dst, ["A", "B", "C"], ["B", "N"], {"B": ("B", "same name")})
    got = out["inp.weight"]
    assert got[:, 0:3].tolist() == w[:, 3:6].tolist()  # B's xyz
    assert not got[:, 3:6].any() and not got[:, 7].any()  # N: no weight yet
    assert got[:, 6].tolist() == w[:, 9 + 1].tolist()  # B's visibility column
    assert out["x_mean"].tolist() == [[3.0, 4.0, 5.0], [-5.0, -5.0, -5.0]]


def test_train_label_from_another_layout_on_a_tiny_budget(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from romo_blender.training import import_torch
    import_torch(1)
    from romo_blender.training.label import train_stage
    card = train_stage("pig", "body", 0.05, batch=8, val_frames=256, out_dir=str(tmp_path / "m"),
                       ckpt_dir=str(tmp_path / "ck"), fresh=True, log=lambda *a, **k: None, eval_every=1.0,
                       align="root", init_from="cmu41")
    start = card["training"]["started_from"]
    assert start["layout"] == "cmu41" and start["markers"]["new"] == ["LTIB", "RTIB"]
    assert card["label_order"] == load_layout("pig").names and (tmp_path / "m" / "pig_body.onnx").is_file()
    # the start is cmu41's labeller: far better than chance on the markers the sets share
    assert card["metrics"]["validation"]["f1"] > 50


# production's solver stores the two hands' equal standardisation once (an Identity): its hands
# must come through too
@pytest.mark.parametrize("layout,source,parts,new_body", [
    ("pig", "cmu41", {"body"}, ["LTIB", "RTIB"]),
    ("frontwaist", "production", {"body", "left_hand", "right_hand"}, ["LIEL", "LKNI", "MBWT", "MFWT", "RIEL", "RKNI"])])
def test_train_solve_from_another_layout_on_a_tiny_budget(tmp_path, layout, source, parts, new_body):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from romo_blender.training import import_torch
    import_torch(1)
    from romo_blender.training.solve_train import train_solver
    card = train_solver(layout, 0.05, batch=32, out_dir=str(tmp_path / "m"), log=lambda *a, **k: None,
                        eval_every=1.0, ckpt_dir=str(tmp_path / "ck"), body_frame="rigid", init_from=source)
    start = card["training"]["body"]["started_from"]
    assert start["layout"] == source and set(start["parts"]) == parts
    assert sorted(start["parts"]["body"]["new"]) == new_body
    assert all(start["parts"][p]["new"] == [] for p in parts - {"body"})
    assert (tmp_path / "m" / f"solve_{layout}.onnx").is_file()


def test_from_a_layout_without_models_is_refused():
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from romo_blender.training.label import build, start_from_onnx
    model, _ = build("body", load_layout("pig"))
    with pytest.raises(RomoError, match="no body model to start from"):
        start_from_onnx(model, load_layout("pig"), "body", "nonexistent_layout")


def test_train_layout_makes_a_custom_layouts_whole_set_from_cmu41(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import json

    from romo_blender.cli import main
    from romo_blender.constants import LAYOUT_DIR
    toml = (open(f"{LAYOUT_DIR}/pig.toml").read().replace('name = "pig"', 'name = "studio_pig"'))
    (tmp_path / "studio_pig.toml").write_text(toml)
    out = tmp_path / "m"
    rc = main(["train", "layout", "--layout", str(tmp_path / "studio_pig.toml"), "--from", "cmu41",
               "--minutes", "0.1", "--eval-every", "2", "--out", str(out), "--checkpoints", str(tmp_path / "ck")])
    assert rc == 0
    for name in ("studio_pig_align", "studio_pig_body", "solve_studio_pig"):
        card = json.loads((out / f"{name}.json").read_text())
        assert card["set"]["from"] == "cmu41" and card["set"]["wall_clock_minutes"] > 0
        assert (out / f"{name}.onnx").is_file()
    assert json.loads((out / "studio_pig_align.json").read_text())["align_target"] == "root"  # cmu41's frame


def test_absent_markers_leave_the_cloud_whole_frames_at_a_time():
    pytest.importorskip("torch")
    from romo_blender.training.label import drop_absent
    rng = np.random.default_rng(0)
    lab = np.tile(np.arange(10), (400, 1))
    pts = rng.normal(size=(400, 10, 3)).astype(np.float32)
    mask = np.ones((400, 10), bool)
    p2, m2 = drop_absent(pts, mask, lab, np.arange(6), (0.5, 3), rng)
    gone = (~m2).sum(1)
    assert 0.4 < np.mean(gone > 0) < 0.6 and gone.max() <= 3  # half the frames, 1-3 markers each
    assert m2[:, 6:].all()  # only the given (body) markers go
    assert not p2[~m2].any() and np.array_equal(p2[m2], pts[m2])


def test_a_hand_network_outputs_map_to_both_hands():
    from romo_blender.body.layouts import load_layout
    from romo_blender.labelling.networks import hand_columns, stage_labels
    for name in ("production", "frontwaist"):
        layout = load_layout(name)
        right, left = hand_columns(layout, stage_labels(layout, "hand", wrist=True))
        names = [layout.names[i] for i in right]
        assert names[-2:] == ["RIHAND", "ROHAND"] and all(layout.parts[i] == "right_hand" for i in right[:-2])
        assert [layout.names[i] for i in left] == ["L" + n[1:] for n in names]
