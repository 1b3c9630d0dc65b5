"""calibrate, solve --subject, process --subject and eval solve --calibrate from the command line."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, needs_solver



def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "romo_blender", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A truth-labelled 8 s ROM and a take of the same performer, as C3D files."""
    from romo_blender.body.layouts import load_layout
    from romo_blender.dev.evaluation.subject import truth_capture
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.synth.rom import rom_take
    from romo_blender.synth.takes import generate_take, seed_subject
    layout = load_layout("production")
    d = tmp_path_factory.mktemp("session")
    write_c3d(truth_capture(rom_take(layout, 2200, seconds=8.0), layout), d / "rom.c3d")
    take = generate_take(layout, 240, seed=2201, subject=seed_subject(layout, 2200))
    write_c3d(truth_capture(take, layout), d / "take.c3d")
    write_c3d(take.capture, d / "raw.c3d")
    return d


@needs_solver
def test_calibrate_then_solve_with_the_subject(session):
    rom = session / "rom.c3d"
    before = rom.read_bytes()
    proc = run_cli("calibrate", rom, "-o", session / "anna.json", "--name", "Anna")
    assert proc.returncode == 0, proc.stderr
    assert "calibrated 'Anna' from 960 frames" in proc.stdout and rom.read_bytes() == before
    sub = json.load(open(session / "anna.json"))
    assert sub["subject"] == "Anna" and sub["layout"] == "production" and len(sub["markers"]) == 77
    proc = run_cli("solve", session / "take.c3d", "-o", session / "take.bvh", "--subject", session / "anna.json",
                   "--npz", session / "take.npz")
    assert proc.returncode == 0, proc.stderr
    assert "(subject Anna)" in proc.stdout
    offsets = np.array([sub["bones"][n]["offset_m"] for n in sub["bones"]])
    assert np.allclose(np.load(session / "take.npz")["offsets"], offsets)
    if not os.path.isfile(os.path.join(ROOT, "models", "production_body.onnx")):
        return  # the raw take needs the labelling networks
    proc = run_cli("process", session / "raw.c3d", "-o", session / "out", "--subject", session / "anna.json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.splitlines()[0])
    assert report["subject"].endswith("anna.json") and report["marker_residual_mm"] < 5
    assert isinstance(report["subject_relabelled"], int)  # the labels were checked against the subject


@needs_solver
def test_bad_subject_files_are_one_error_line(session):
    (session / "broken.json").write_text("{")
    proc = run_cli("solve", session / "take.c3d", "-o", session / "x.bvh", "--subject", session / "broken.json")
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0
    assert "broken.json: not a subject file (invalid JSON" in proc.stderr
    proc = run_cli("process", session / "raw.c3d", "-o", session / "refused", "--subject", session / "nope.json")
    assert proc.returncode == 2 and "nope.json: subject file not found" in proc.stderr
    assert not os.path.exists(session / "refused" / "raw.bvh")  # refused before any take
    proc = run_cli("calibrate", session / "rom.c3d", "-o", session / "rom.c3d")
    assert proc.returncode == 2 and "must end in .json" in proc.stderr
    proc = run_cli("calibrate", session / "raw.c3d", "-o", session / "raw.json")
    assert proc.returncode == 2 and "label the capture first" in proc.stderr


@needs_solver
def test_eval_solve_calibrate_reports_the_keys():
    proc = run_cli("eval", "solve", "--calibrate", "--subjects", "1", "--takes", "1", "--frames", "120",
                   "--rom-seconds", "6", "--seed", "2300", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for way in ("", "calibrated_", "subject_", "subject_oracle_"):
        for key in ("body_mpjpe_cm", "body_mpjre_deg", "hand_mpjpe_cm", "hand_mpjre_deg"):
            assert np.isfinite(out[way + key])
    assert 0 < out["calibration_bone_length_mm"] < 5 and 0 < out["calibration_marker_offset_mm"] < 10
    assert out["subject_oracle_body_mpjpe_cm"] < out["body_mpjpe_cm"]
    # one row per session: with one subject and one take its figures are the means
    (row,) = out["subjects"]
    assert row["seed"] == 2300 and row["solver"] in ("shipped", "wide")
    assert row["subject_body_mpjre_deg"] == round(out["subject_body_mpjre_deg"], 4)
    assert row["marker_offset_mm"] == round(out["calibration_marker_offset_mm"], 3)
