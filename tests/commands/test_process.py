"""process: a folder of takes, one of them corrupt, -j 2."""

import glob
import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT

MODELS = os.path.join(ROOT, "models")


@pytest.fixture
def models():
    need = ["production_align.onnx", "production_seg.onnx", "production_body.onnx",
            "production_hand.onnx", "solve_production.onnx"]
    missing = [n for n in need if not os.path.isfile(os.path.join(MODELS, n))]
    if missing:
        pytest.skip(f"models not built: {', '.join(missing)}")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "romo_blender", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


def test_batch_with_a_corrupt_take(tmp_path, models):
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.synth.takes import generate_take
    takes = tmp_path / "takes"
    takes.mkdir()
    for seed in (1, 2):
        write_c3d(generate_take("production", n_frames=240, seed=seed).capture, takes / f"t{seed}.c3d")
    (takes / "broken.c3d").write_bytes(b"\x50" * 700)
    out = tmp_path / "out"
    proc = run_cli("process", *sorted(glob.glob(str(takes / "*.c3d"))), "-o", out, "-j", "2")
    assert proc.returncode == 2
    errors = [l for l in proc.stderr.splitlines() if l.startswith("error: ")]
    assert len(errors) == 1 and "broken.c3d" in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    printed = {os.path.basename(r["input"]): r for r in map(json.loads, proc.stdout.splitlines())}
    assert all(json.loads(line)["take"] in ("t1", "t2") for line in proc.stdout.splitlines())  # JSON only
    for stage in ("reading", "labelling 0%", "labelling 100%", "tracklets", "solving 100%", "writing"):
        assert f"t1.c3d: {stage}\n" in proc.stderr and f"t2.c3d: {stage}\n" in proc.stderr  # from the workers
    for seed in (1, 2):
        report = json.loads((out / f"t{seed}.report.json").read_text())
        assert report["frames"] == 240 and os.path.isfile(report["bvh"])
        assert os.path.isfile(out / f"t{seed}.labelled.c3d") and os.path.isfile(out / f"t{seed}.quality.png")
        # the HTML report beside them, named in the JSON and in the printed line
        assert report["report_html"] == str(out / f"t{seed}.report.html") == printed[f"t{seed}.c3d"]["report_html"]
        page = open(report["report_html"], encoding="utf-8").read()
        assert page.count('<tr data-marker="') + page.count('<tr class="worst" data-marker="') == 77
        assert f'{report["marker_residual_mm"]:g} mm' in page and f't{seed}: capture quality' in page
        assert sum(report["outlier_markers"].values()) == report["outlier_samples"]


def test_bad_arguments_fail_clearly(tmp_path):
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "--layout", "nope")
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "--null-threshold", "3")
    assert proc.returncode == 2 and "null-threshold" in proc.stderr
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "-j", "0")
    assert proc.returncode == 2 and "-j" in proc.stderr
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "--outlier-distance", "-0.1")
    assert proc.returncode == 2 and "outlier-distance" in proc.stderr


def _truncated_take(tmp_path):
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.synth.takes import generate_take
    whole = tmp_path / "whole.c3d"
    write_c3d(generate_take("production", n_frames=300, seed=3).capture, whole)
    data = whole.read_bytes()
    short = tmp_path / "short.c3d"
    short.write_bytes(data[:len(data) * 2 // 3])  # two thirds of the frames
    return short


def test_truncated_take_is_refused_then_processed_when_allowed(tmp_path, models):
    short = _truncated_take(tmp_path)
    out = tmp_path / "out"
    proc = run_cli("process", short, "-o", out, "--no-solve")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"error: {short}: truncated: header declares 300 frames, the file holds" in proc.stderr
    assert not list(out.glob("short*"))  # nothing written for a refused take
    proc = run_cli("process", short, "-o", out, "--no-solve", "--allow-truncated")
    assert proc.returncode == 0, proc.stderr
    assert "warning:" in proc.stderr and "header declares 300 frames" in proc.stderr
    report = json.loads((out / "short.report.json").read_text())
    assert report["frames_declared"] == 300 and 150 < report["frames_read"] < 300 == report["frames_declared"]
    assert report["frames"] == report["frames_read"]


def test_failure_half_way_leaves_no_output_under_its_final_name(tmp_path, models, monkeypatch):
    """A take whose BVH write fails (disk full, here an injected OSError after half the
    file): neither its labelled C3D nor a half BVH appears, and no temporary file stays."""
    from romo_blender.commands import process
    from romo_blender.io import bvh_write
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.solving.params import SolveParams
    from romo_blender.synth.takes import generate_take
    from romo_blender.tracking.tracklets import TrackletParams
    take = tmp_path / "t.c3d"
    write_c3d(generate_take("production", n_frames=120, seed=4).capture, take)
    real_open = bvh_write.atomic_open

    def failing_open(path, mode="w"):
        class Half:
            def __enter__(self):
                self.cm = real_open(path, mode)
                self.fh = self.cm.__enter__()
                return self

            def write(self, text):
                self.fh.write(text[:len(text) // 2])
                raise OSError(28, "No space left on device")

            def __exit__(self, *exc):
                return self.cm.__exit__(*exc)
        return Half()

    monkeypatch.setattr(bvh_write, "atomic_open", failing_open)
    out = tmp_path / "out"
    out.mkdir()
    options = {"layout": "production", "per_frame": False, "no_solve": False, "blend": False,
               "params": TrackletParams(), "solve": SolveParams(), "null_threshold": 0.5}
    report = process.process_one(str(take), str(out), options)
    assert "cannot write its outputs (No space left on device)" in report["error"]
    assert os.listdir(out) == []


def test_labelled_c3d_in_a_studios_names_and_a_bad_alias_file(tmp_path, models):
    from romo_blender.io.c3d_io import read_c3d, write_c3d
    from romo_blender.synth.takes import generate_take
    take = tmp_path / "take.c3d"
    write_c3d(generate_take("production", n_frames=120, seed=5).capture, take)
    (tmp_path / "names.toml").write_text('[aliases]\nL_Knee = "LKNE"\nR_Knee = "RKNE"\n')
    out = tmp_path / "out"
    proc = run_cli("process", take, "-o", out, "--no-solve", "--alias", tmp_path / "names.toml")
    assert proc.returncode == 0, proc.stderr
    labels = read_c3d(out / "take.labelled.c3d").labels
    assert {"L_Knee", "R_Knee", "LFHD"} <= set(labels) and "LKNE" not in labels
    (tmp_path / "bad.toml").write_text('[aliases]\nL_Knee = "KNEE"\n')
    proc = run_cli("process", take, "-o", out, "--no-solve", "--alias", tmp_path / "bad.toml")
    assert proc.returncode == 2 and "aliases name no marker of layout 'production': L_Knee = 'KNEE'" in proc.stderr


def test_hands_off_labels_a_body_only_take_and_says_so(tmp_path, models):
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.synth.takes import generate_take
    write_c3d(generate_take("production", n_frames=60, seed=4).capture, tmp_path / "t.c3d")
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "out", "--hands", "off", "--no-solve")
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "out" / "t.report.json").read_text())
    assert any("no finger markers" in w for w in report["warnings"])
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "out", "--hands", "maybe")
    assert proc.returncode == 2 and "--hands" in proc.stderr and "Traceback" not in proc.stderr


def test_another_labs_placement_is_labelled_by_its_variant_and_the_report_says_so(tmp_path, models):
    from dataclasses import replace

    from romo_blender.body.layouts import load_layout
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.labelling.placement_variants import variants_for
    from romo_blender.synth.takes import generate_take
    if not variants_for("production"):
        pytest.skip("models/variants/ has no production variant")
    prod = load_layout("production")
    lab = replace(prod, placement={**prod.placement, "probability": 1.0})
    write_c3d(generate_take(lab, n_frames=60, seed=71).capture, tmp_path / "t.c3d")
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "out", "--no-solve")
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "out" / "t.report.json").read_text())
    assert report["placement"]["networks"] == "wide" and set(report["placement"]["fits"]) == {"shipped", "wide"}
    assert any("placed as another lab places them" in w for w in report["warnings"])
    assert report["placement"]["rom_networks"] is False
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "rom", "--no-solve", "--rom")
    assert proc.returncode == 0, proc.stderr
    rom = json.loads((tmp_path / "rom" / "t.report.json").read_text())
    assert rom["placement"]["networks"] == "wide" and rom["placement"]["rom_networks"] is True
    assert any("placement range-of-motion networks" in w for w in rom["warnings"])
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "out2", "--no-solve", "--placement", "shipped")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "out2" / "t.report.json").read_text())["placement"]["networks"] == "shipped"
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "out4", "--no-solve", "--rom", "--placement",
                   "shipped")  # a ROM the artist gives the shipped networks: they label it, as any take
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "out4" / "t.report.json").read_text())["placement"] == {
        "networks": "shipped", "fits": {}, "rom_networks": False}
    proc = run_cli("process", tmp_path / "t.c3d", "-o", tmp_path / "out3", "--placement", "narrow")
    assert proc.returncode == 2 and "no placement variant 'narrow'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out3").exists() or not os.listdir(tmp_path / "out3")
