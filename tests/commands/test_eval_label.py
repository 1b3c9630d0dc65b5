"""eval label on labelled C3D files: the per-take table, confusions and injected swaps."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT


def labelled_c3d(path, seed):
    """A synthetic cmu41 take written as a labelled C3D (one column per marker, gaps invalid)."""
    from romo_blender.body.layouts import load_layout
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.labelling.labelled_take import assemble
    from romo_blender.synth.takes import generate_take
    layout = load_layout("cmu41")
    take = generate_take(layout, n_frames=240, seed=seed, noise="production")
    truth = take.truth["point_marker"].astype(np.int64)
    markers = assemble(take.capture, np.where(truth >= 0, truth, -1), layout.names).markers
    write_c3d(markers, path)
    return path


@pytest.fixture
def cmu41_models():
    for name in ("cmu41_align.onnx", "cmu41_body.onnx"):
        if not os.path.isfile(os.path.join(ROOT, "models", name)):
            pytest.skip(f"model {name} not built")


def test_folder_per_take_table_confusions_and_injected_swaps(tmp_path, cmu41_models):
    for seed in (5, 6):
        labelled_c3d(tmp_path / f"take{seed}.c3d", seed)
    proc = subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--c3d", str(tmp_path),
                           "--confusions", "3", "--inject-swap", "LTHI,LKNE", "--inject-swap", "LELB,RELB",
                           "--json"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert [r["take"] for r in out["per_take"]] == ["take5", "take6"]
    assert all(r["frames"] == 240 and 90 < r["body_f1"] <= 100 for r in out["per_take"])
    assert len(out["confusions"]) <= 3 and all("longest_spans" in c for c in out["confusions"])
    inj = out["injected_swaps"]
    assert inj["injected"] == 4 and len(inj["rows"]) == 4
    for row in inj["rows"]:  # the injected swap costs F1; the take check gives it back
        assert row["body_f1_injected"] < row["body_f1_after"], row
        assert row["restored"] and row["swaps"] == [row["pair"]], row


def test_bad_inject_swap_names_the_problem(tmp_path, cmu41_models):
    labelled_c3d(tmp_path / "t.c3d", 5)
    proc = subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--c3d", str(tmp_path / "t.c3d"),
                           "--inject-swap", "LTHI,NOPE"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "'NOPE' is not a marker of layout 'cmu41'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_take_check_alone_on_true_labels_with_every_standard_swap():
    proc = subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--synth", "--layout", "cmu41",
                           "--seeds", "7", "--frames", "300", "--truth-labels", "--inject-swap", "all", "--json"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    inj = json.loads(proc.stdout)["injected_swaps"]
    assert inj["injected"] == 28 and inj["clean_changed"] == []
    # The wrist-bar pairs (2 of 28) are out of its reach (README); nearly all the rest come back.
    assert inj["restored"] >= 24, inj["missed"]


def test_reduced_synthetic_sets_and_their_bad_names():
    base = [sys.executable, "-m", "romo_blender", "eval", "label", "--synth", "--layout", "pig", "--seeds", "7",
            "--frames", "120"]
    if not os.path.isfile(os.path.join(ROOT, "models", "pig_body.onnx")):
        pytest.skip("model pig_body.onnx not built")
    proc = subprocess.run(base + ["--drop-markers", "RTIB,LTHI", "--json", "--confusions"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["drop_markers"] == "RTIB,LTHI"
    assert all(c["true"] not in ("RTIB", "LTHI") for c in out["confusions"])  # no point of theirs is left
    proc = subprocess.run(base + ["--drop-markers", "RTIB,NOPE"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "NOPE not in layout pig" in proc.stderr and "Traceback" not in proc.stderr


def test_a_take_in_other_names_evaluates_identically_through_alias(tmp_path, cmu41_models):
    from romo_blender.io.c3d_io import read_c3d, write_c3d
    plain = labelled_c3d(tmp_path / "plain.c3d", 8)
    cap = read_c3d(plain)
    cap.labels = ["L_Knee" if l == "LKNE" else "Head_Front_L" if l == "LFHD" else l for l in cap.labels]
    write_c3d(cap, tmp_path / "renamed.c3d")
    (tmp_path / "names.toml").write_text('[aliases]\nL_Knee = "LKNE"\nHead_Front_L = "LFHD"\n')

    def f1(*extra):
        proc = subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--json", *map(str, extra)],
                              capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)["body_f1"]

    assert f1("--c3d", plain) == f1("--c3d", tmp_path / "renamed.c3d", "--alias", tmp_path / "names.toml")
    assert f1("--c3d", tmp_path / "renamed.c3d") < f1("--c3d", plain)  # without: two markers count as ghosts


def test_fingerless_takes_are_listed():
    from romo_blender.body.layouts import load_layout
    layout = load_layout("production")
    if not all(os.path.isfile(os.path.join(ROOT, "models", f"production_{s}.onnx")) for s in ("align", "seg", "body", "hand")):
        pytest.skip("production models not built")
    fingers = ",".join(n for n, part in zip(layout.names, layout.parts) if part != "body")
    out = {}
    for drop in (fingers, "0"):
        proc = subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--synth", "--seeds", "2000",
                               "--frames", "40", "--drop-markers", drop, "--json"],
                              capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr
        out[drop] = json.loads(proc.stdout)["fingerless_takes"]
    assert out[fingers] == ["seed2000"] and out["0"] == []


def test_a_file_naming_two_markers_the_other_way_round_is_scored_with_file_swapped(tmp_path, cmu41_models):
    # vicon53's squat take names MT1 / MT5 the other way round from anatomy (and from the lab's
    # other take): --file-swapped exchanges the two in the truth, so the labels are scored as
    # the geometry has them; the labeller runs on the same points either way
    from romo_blender.io.c3d_io import read_c3d, write_c3d
    plain = labelled_c3d(tmp_path / "plain.c3d", 8)
    cap = read_c3d(plain)
    cap.labels = [{"LTHI": "LKNE", "LKNE": "LTHI"}.get(l, l) for l in cap.labels]
    write_c3d(cap, tmp_path / "reversed.c3d")

    def run(*extra):
        return subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--json", *map(str, extra)],
                              capture_output=True, text=True, cwd=ROOT)

    def f1(*extra):
        proc = run(*extra)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)["body_f1"]

    base = f1("--c3d", plain)
    assert f1("--c3d", tmp_path / "reversed.c3d") < base - 2  # two markers wrong in every frame
    assert f1("--c3d", tmp_path / "reversed.c3d", "--file-swapped", "LTHI,LKNE") == base
    bad = run("--c3d", plain, "--file-swapped", "LTHI,NOPE")
    assert bad.returncode == 2 and "--file-swapped: 'NOPE' is not a marker of layout 'cmu41'" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_rom_takes_are_the_calibration_sessions_roms_and_bad_use_is_named():
    """--rom scores the ROM `eval solve --calibrate` calibrates each session from (same subject,
    motion and noise), so the chain's labelled ROM can be measured on its own."""
    from romo_blender.body.layouts import load_layout
    from romo_blender.dev.evaluation.label import rom_case
    from romo_blender.synth.rom import rom_take
    from romo_blender.synth.takes import seed_subject
    layout = load_layout("cmu41")
    case = rom_case(layout, 7, 6.0, "production")
    session = rom_take(layout, 7, 6.0, subject=seed_subject(layout, 7))
    assert case.capture.name == "rom7" and case.capture.n_frames == session.capture.n_frames == 720
    np.testing.assert_array_equal(case.capture.positions, session.capture.positions)
    np.testing.assert_array_equal(case.truth["point_marker"], session.truth["point_marker"])
    base = [sys.executable, "-m", "romo_blender", "eval", "label"]
    for extra, message in ((["--synth", "--rom", "0"], "--rom must be a positive number of seconds, got 0"),
                           (["--synth", "--rom", "6", "--acro", "0.2"], "--rom takes follow the ROM's own phases"),
                           (["--c3d", "x.c3d", "--rom", "6"], "--rom makes synthetic ROM takes: it goes with --synth"),
                           (["--synth", "--rom-as-take"], "--rom-as-take labels --rom's ROM takes as any take: it "
                                                          "goes with --rom SECONDS"),
                           (["--c3d", "x.c3d", "--rom-as-take"], "it goes with --synth --rom SECONDS")):
        proc = subprocess.run(base + extra, capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_rom_takes_are_labelled_and_scored(cmu41_models):
    proc = subprocess.run([sys.executable, "-m", "romo_blender", "eval", "label", "--synth", "--layout", "cmu41",
                           "--rom", "6", "--seeds", "7,8", "--json"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["rom_seconds"] == 6 and out["frames"] == 1440 and out["rom_as_take"] is False
    assert [(r["take"], r["frames"]) for r in out["per_take"]] == [("rom7", 720), ("rom8", 720)]
    assert 50 < out["body_f1"] <= 100
