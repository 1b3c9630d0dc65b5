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
        "halfway.c3d": (good[:1100], "truncated|outside the file"),
        "garbage.c3d": (os.urandom(4096), "not a C3D file|cannot read|outside the file"),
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


def take_300(tmp_path):
    pts = np.random.default_rng(1).uniform(0, 1000, (300, 4, 3))
    return write_raw_c3d(tmp_path / "take300.c3d", pts, list("ABCD"))


def cut(src, dst, n_bytes):
    dst.write_bytes(open(src, "rb").read()[:n_bytes])
    return dst


def test_truncated_take_is_refused_with_both_counts(tmp_path):
    short = cut(take_300(tmp_path), tmp_path / "short.c3d", 3000)
    with pytest.raises(RomoError) as info:
        read_c3d(short)
    msg = str(info.value)
    assert msg.startswith(str(short)) and "truncated: header declares 300 frames, the file holds" in msg
    held = int(msg.rsplit(" ", 1)[1])
    assert 0 <= held < 300
    cap = read_c3d(short, allow_truncated=True) if held else None
    if cap is not None:
        assert cap.n_frames == held and cap.frames_declared == 300 and cap.truncated


def test_whole_file_is_not_truncated(tmp_path):
    cap = read_c3d(take_300(tmp_path))
    assert cap.n_frames == cap.frames_declared == 300 and not cap.truncated


def _set_word(path, word, value, dst):
    data = bytearray(open(path, "rb").read())
    data[2 * word:2 * word + 2] = (value % 65536).to_bytes(2, "little")
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("word, value, why", [
    (0, 0x5000, "parameter section points outside the file"),  # parameter block 0
    (0, 0x50FF, "parameter section points outside the file"),  # block 255 of a short file
    (0, 0x4102, "not a C3D file"),  # header key
    (4, 5000, "truncated: header declares 5000 frames"),  # last frame far past the data
    (8, 0, "data section points outside the file"),  # data start block 0
])
def test_impossible_header_values_are_named(tmp_path, word, value, why):
    src = take_300(tmp_path)
    bad = _set_word(src, word, value, tmp_path / "bad.c3d")
    # The header alone must decide: POINT:DATA_START / FRAMES would otherwise correct it.
    if word in (4, 8):
        data = bytearray(open(bad, "rb").read())
        for name in (b"DATA_START", b"FRAMES"):
            i = data.find(name)
            if i > 0:
                data[i:i + len(name)] = b"X" * len(name)  # the parameter gets another name
        bad.write_bytes(bytes(data))
    with pytest.raises(RomoError, match=why):
        read_c3d(bad)


def test_scale_zero_and_bad_rate_are_named(tmp_path):
    src = take_300(tmp_path)
    data = bytearray(open(src, "rb").read())
    for name, value, why in ((b"SCALE", 0.0, "POINT:SCALE is 0"), (b"RATE", float("nan"), "POINT:RATE is nan"),
                             (b"RATE", -25.0, "POINT:RATE is -25")):
        d = bytearray(data)
        i = d.find(name)
        # name, then the 2-byte offset, type, dims count (0: a scalar), value
        at = i + len(name) + 4
        assert d[at - 2] == 4 and d[at - 1] == 0
        d[at:at + 4] = np.float32(value).tobytes()
        bad = tmp_path / f"bad_{name.decode()}.c3d"
        bad.write_bytes(bytes(d))
        with pytest.raises(RomoError, match=why):
            read_c3d(bad)


def test_cli_truncated_take_exit_2_then_allowed(tmp_path):
    short = cut(take_300(tmp_path), tmp_path / "short.c3d", 4000)
    proc = run_cli("inspect", short)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"error: {short}: truncated: header declares 300 frames, the file holds" in proc.stderr
    proc = run_cli("inspect", "--allow-truncated", short)
    assert proc.returncode == 0 and "warning:" in proc.stderr and "header declares 300" in proc.stdout


def test_fuzzed_small_take_reads_or_raises_the_project_error(tmp_path):
    """Mutants of every kind, each read in a child process: none may crash, hang or raise
    anything but a one-line RomoError naming the file."""
    import random

    from romo_blender.dev.fuzz import KINDS, mutate, run_mutant
    data = open(take_300(tmp_path), "rb").read()
    outcomes = {}
    for i in range(48):
        kind = KINDS[i % len(KINDS)]
        path = tmp_path / f"m{i}_{kind}.c3d"
        path.write_bytes(mutate(data, kind, random.Random(i)))
        outcome, detail, _ = run_mutant(path, timeout=60)
        assert outcome in ("ok", "error"), (kind, outcome, detail)
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("error", 0) > 0  # the damage is real: some mutants must be refused


def test_a_reader_that_hangs_is_stopped_in_its_child_process(tmp_path):
    """ezc3d 1.7.2 loops forever on this parameter-section mutant (found by the fuzz): in
    its child process that is one error after the time limit; the project's reader reads it."""
    import random
    import time

    from romo_blender.dev.fuzz import mutate
    from romo_blender.io.c3d_native import ChildReadError, read_in_child
    pts = np.random.default_rng(0).uniform(0, 1000, (60, 8, 3))
    good = write_raw_c3d(tmp_path / "good.c3d", pts, [f"M{i}" for i in range(8)])
    bad = tmp_path / "hang.c3d"
    bad.write_bytes(mutate(open(good, "rb").read(), "params", random.Random(9)))
    t = time.perf_counter()
    with pytest.raises(ChildReadError, match="ezc3d gave no answer in 3 s"):
        read_in_child(str(bad), "ezc3d", timeout=3)
    assert time.perf_counter() - t < 30
    assert read_c3d(bad).n_frames == 60
