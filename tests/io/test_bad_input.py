"""Every bad file or parameter gives one clear line, never a traceback."""

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, write_raw_c3d
from romo_blender.io.c3d_io import read_c3d, write_c3d
from romo_blender.io.capture import Capture
from romo_blender.errors import RomoError


def good_file(tmp_path):
    pts = np.random.default_rng(0).uniform(0, 1000, (30, 3, 3))
    return write_raw_c3d(tmp_path / "good.c3d", pts, ["A", "B", "C"])


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "romo_blender", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


def bad_files(tmp_path):
    good = open(good_file(tmp_path), "rb").read()
    cases = {
        "empty.c3d": (b"", "empty"),
        "truncated.c3d": (good[:300], "truncated"),
        "halfway.c3d": (good[:1100], "cannot read"),
        "garbage.c3d": (os.urandom(4096), "cannot read"),
        "notes.txt": (good, "not a .c3d"),
    }
    for name, (data, _) in cases.items():
        (tmp_path / name).write_bytes(data)
    return {tmp_path / n: why for n, (_, why) in cases.items()}


def test_bad_files_raise_clear_errors(tmp_path):
    for path, why in bad_files(tmp_path).items():
        with pytest.raises(RomoError, match=why) as info:
            read_c3d(path)
        assert str(info.value).startswith(str(path))
    with pytest.raises(RomoError, match="not found"):
        read_c3d(tmp_path / "nope.c3d")
    with pytest.raises(RomoError, match="folder"):
        read_c3d(tmp_path)


def test_zero_points_and_nan(tmp_path):
    with pytest.raises(RomoError, match="no marker points"):
        read_c3d(write_raw_c3d(tmp_path / "zero.c3d", np.zeros((10, 0, 3)), []))
    pts = np.full((10, 2, 3), np.nan)
    cap = read_c3d(write_raw_c3d(tmp_path / "nan.c3d", pts, ["A", "B"]))
    assert cap.missing_fraction() == 1.0


def test_bad_parameters():
    with pytest.raises(RomoError, match="up_axis"):
        from romo_blender.io.c3d_io import RawC3D, raw_to_capture
        raw_to_capture(RawC3D(np.zeros((2, 1, 3)), np.zeros((2, 1)), ["A"], 100.0), up_axis="W")


def test_read_only_output_folder(tmp_path):
    cap = Capture(np.zeros((3, 1, 3), np.float32) + 1, ["A"], 100.0)
    if os.geteuid() == 0:  # root writes through permission bits: use a read-only place
        target = "/sys/romo_test.c3d"
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        target = ro / "out.c3d"
    with pytest.raises(RomoError, match="cannot write|not writable"):
        write_c3d(cap, target)
    with pytest.raises(RomoError, match="does not exist"):
        write_c3d(cap, tmp_path / "missing" / "out.c3d")


def test_cli_inspect_reports_each_bad_file_on_one_line(tmp_path):
    files = list(bad_files(tmp_path)) + [tmp_path / "nope.c3d", good_file(tmp_path)]
    proc = run_cli("inspect", *files)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    errors = [l for l in proc.stderr.splitlines() if l.startswith("error: ")]
    assert len(errors) == len(files) - 1, proc.stderr
    assert "good.c3d" in proc.stdout and "frames   30" in proc.stdout


def test_cli_inspect_good_file_exits_zero(tmp_path):
    proc = run_cli("inspect", good_file(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "rate     120 Hz" in proc.stdout and "points   3" in proc.stdout


@pytest.mark.shared
def test_cli_inspect_every_shared_file(shared_data):
    import glob
    files = sorted(glob.glob(os.path.join(shared_data, "c3d", "*", "*.c3d")))
    proc = run_cli("inspect", *files)
    assert "Traceback" not in proc.stderr
    errors = [l for l in proc.stderr.splitlines() if l.startswith("error: ")]
    assert len(errors) + proc.stdout.count("\n  frames ") == len(files)
