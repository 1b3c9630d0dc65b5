"""Damaged C3D files through the Blender import: an error report, never a dead Blender,
and the scene as it was. The kinds are those the fuzz found crashing or hanging
Blender before the project's own reader checked every file (ezc3d's hang on a
parameter-section corruption among them)."""

import random

import numpy as np
import pytest

from conftest import write_raw_c3d

pytestmark = pytest.mark.blender


def small_take(tmp_path):
    pts = np.random.default_rng(0).uniform(0, 1000, (60, 8, 3))
    return write_raw_c3d(tmp_path / "good.c3d", pts, [f"M{i}" for i in range(8)])


def damaged(tmp_path, kind):
    from romo_blender.dev.fuzz import mutate
    data = bytearray(open(small_take(tmp_path), "rb").read())
    if kind == "truncated":
        data = data[:len(data) - 700]
    elif kind == "header_count":  # last frame far past the data, POINT:FRAMES renamed away
        data[8:10] = (5000).to_bytes(2, "little")
        i = data.find(b"FRAMES")
        data[i:i + 6] = b"XXXXXX"
    elif kind == "parameter_section":  # POINT:LABELS' dimensions corrupted: 255 x 255 x 255 chars
        i = data.find(b"\x06\x01LABELS")  # 6 chars, group 1 (POINT)
        data[i + 11] = 3
        data[i + 12:i + 15] = b"\xff\xff\xff"
    elif kind == "ezc3d_hang":  # this mutant made ezc3d 1.7.2 loop forever
        data = bytearray(mutate(bytes(data), "params", random.Random(9)))
    path = tmp_path / f"{kind}.c3d"
    path.write_bytes(bytes(data))
    return str(path)


def scene_state(bpy):
    return sorted(o.name for o in bpy.data.objects), sorted(c.name for c in bpy.data.collections)


@pytest.mark.parametrize("kind", ["truncated", "header_count", "parameter_section"])
def test_damaged_file_gives_an_error_report_and_the_scene_survives(scene, tmp_path, kind):
    import bpy
    assert bpy.ops.romo.import_c3d(filepath=str(small_take(tmp_path))) == {"FINISHED"}
    before = scene_state(bpy)
    path = damaged(tmp_path, kind)
    with pytest.raises(RuntimeError) as info:  # bpy.ops raises the operator's ERROR report
        bpy.ops.romo.import_c3d(filepath=path)
    msg = str(info.value)
    assert path in msg and "Traceback" not in msg, msg
    assert "truncated" in msg or "damaged" in msg, msg
    assert scene_state(bpy) == before  # nothing half-imported, the earlier take intact
    assert len(bpy.data.collections["good raw"].objects) == 8


def test_truncated_file_imports_with_the_option_and_a_warning(scene, tmp_path):
    import bpy
    path = damaged(tmp_path, "truncated")
    assert bpy.ops.romo.import_c3d(filepath=path, allow_truncated=True) == {"FINISHED"}
    take = bpy.data.collections["truncated"]
    assert take["romo_frames_declared"] == 60
    assert 0 < scene.frame_end - scene.frame_start + 1 < 60
    from conftest import addon_module
    store = addon_module("take_store")
    import os
    os.remove(take["romo_cache"])  # the source is read again, still allowed
    assert store.capture_for_collection(take).n_frames == scene.frame_end - scene.frame_start + 1


def test_file_that_hung_ezc3d_reads_here(scene, tmp_path):
    import bpy
    path = damaged(tmp_path, "ezc3d_hang")
    assert bpy.ops.romo.import_c3d(filepath=path) == {"FINISHED"}
