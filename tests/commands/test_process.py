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
    for seed in (1, 2):
        report = json.loads((out / f"t{seed}.report.json").read_text())
        assert report["frames"] == 240 and os.path.isfile(report["bvh"])
        assert os.path.isfile(out / f"t{seed}.labelled.c3d") and os.path.isfile(out / f"t{seed}.quality.png")


def test_bad_arguments_fail_clearly(tmp_path):
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "--layout", "nope")
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "--null-threshold", "3")
    assert proc.returncode == 2 and "null-threshold" in proc.stderr
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "-j", "0")
    assert proc.returncode == 2 and "-j" in proc.stderr
    proc = run_cli("process", "x.c3d", "-o", tmp_path, "--outlier-distance", "-0.1")
    assert proc.returncode == 2 and "outlier-distance" in proc.stderr
