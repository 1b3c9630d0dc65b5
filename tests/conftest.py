"""Shared fixtures. Tests never need ../shared: those that read it skip without it."""

import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from romo_blender.constants import REPO_ROOT as ROOT, SHARED_DATA
from romo_blender.dev.scratch import scratch_dir

# One scratch folder per run, removed when it ends: bpy's user folder (an installed copy of the
# extension, ~150 MB) and the temp folder, where unsaved scenes keep their take caches and
# Blender its session files. Left behind, repeated runs filled the CI disk ("No space left").
_SCRATCH = scratch_dir("romo_test_")
# bpy reads this once, at import: point it at a private folder before any test imports bpy.
os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(_SCRATCH, "user"))
os.environ["TMPDIR"] = os.path.join(_SCRATCH, "tmp")  # subprocesses inherit it
for _folder in (os.environ["BLENDER_USER_RESOURCES"], os.environ["TMPDIR"]):
    os.makedirs(_folder, exist_ok=True)
tempfile.tempdir = None  # gettempdir() reads TMPDIR again


def studio_placed(layout):
    """The layout with its subjects all placed the layout's own way ([placement] off): for tests
    of the solver's mechanics, whose networks were trained on that placement."""
    from dataclasses import replace
    return replace(layout, placement={})


@pytest.fixture
def shared_data():
    if not os.path.isdir(SHARED_DATA):
        pytest.skip("../shared/data is absent (real captures are not part of a clone)")
    return SHARED_DATA


def write_raw_c3d(path, points_mm, labels, rate=120.0, units="mm", x_screen=None, y_screen=None,
                  residuals=None, point_groups=None):
    """A C3D written directly with ezc3d, to test what other writers put in files.

    points_mm: [frames, points, 3] in the file's own units and axes, NaN = invalid.
    """
    import ezc3d

    T, P, _ = points_mm.shape
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c.add_parameter("POINT", "UNITS", [units])
    if x_screen:
        c.add_parameter("POINT", "X_SCREEN", [x_screen])
        c.add_parameter("POINT", "Y_SCREEN", [y_screen])
    for group, names in (point_groups or {}).items():
        c.add_parameter("POINT", group, list(names))
    data = np.ones((4, P, T))
    missing = np.isnan(points_mm[..., 0])
    data[:3] = np.nan_to_num(points_mm).transpose(2, 1, 0)
    c["data"]["points"] = data
    res = np.zeros((T, P)) if residuals is None else residuals.copy()
    res[missing] = -1
    c["data"]["meta_points"]["residuals"] = res.T[None]
    c["data"]["meta_points"]["camera_masks"] = np.zeros((7, P, T), dtype=bool)
    c.write(str(path))
    return path


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory):
    """The linux-x64 extension zip, built with Blender's own builder from this checkout."""
    pytest.importorskip("bpy", reason="bpy module not installed")
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build_extension.py"),
                           "--output-dir", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = [f for f in os.listdir(out) if f.endswith("linux_x64.zip")]
    assert zips, os.listdir(out)
    return os.path.join(out, zips[0])


@pytest.fixture(scope="session")
def blender(extension_zip):
    """bpy with the extension installed from its zip and enabled."""
    from romo_blender.dev.blender_session import import_bpy, install_zip

    bpy = import_bpy()
    install_zip(extension_zip)
    assert hasattr(bpy.ops.romo, "import_c3d")
    return bpy


@pytest.fixture
def scene(blender):
    blender.ops.wm.read_homefile(use_empty=True)
    return blender.context.scene


def addon_module(name):
    """A module of the installed extension (operators.<name>)."""
    import importlib
    return importlib.import_module(f"bl_ext.user_default.romo.operators.{name}")


def import_synthetic_take(tmp_path, name, frames, seed, take=None):
    """A generated production take (placed the studio's way; or ``take``, a synth Take) written as C3D and imported;
    returns (take collection, true labels [T, P]: marker index, -1 for ghosts and empty slots)."""
    import bpy
    from romo_blender.body.layouts import load_layout
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.synth.takes import generate_take
    take = take or generate_take(studio_placed(load_layout("production")), n_frames=frames, seed=seed,
                                 noise="production")
    path = tmp_path / f"{name}.c3d"
    write_c3d(take.capture, path)
    assert bpy.ops.romo.import_c3d(filepath=str(path)) == {"FINISHED"}
    truth = np.where(take.truth["point_marker"] >= 0, take.truth["point_marker"], -1).astype(np.int32)
    return bpy.data.collections[name], truth


SOLVER_MODEL = os.path.join(ROOT, "models", "solve_production.onnx")
needs_solver = pytest.mark.skipif(not os.path.isfile(SOLVER_MODEL),
                                  reason="models/solve_production.onnx is not built (python -m romo_blender train solve)")


@pytest.fixture
def solver_model():
    """Skips where the shipped production solver is absent."""
    if not os.path.isfile(SOLVER_MODEL):
        pytest.skip("models/solve_production.onnx is not built (python -m romo_blender train solve)")


LABEL_MODELS = ["production_align", "production_seg", "production_body", "production_hand"]


@pytest.fixture
def label_models():
    """Skips where the shipped production labelling networks are absent."""
    missing = [n for n in LABEL_MODELS if not os.path.isfile(os.path.join(ROOT, "models", n + ".onnx"))]
    if missing:
        pytest.skip(f"labelling models not built: {', '.join(missing)}")


def truth_label(coll, truth):
    """Label an imported synthetic take with its truth (as the Label step would store it);
    returns the LabelState class."""
    import bpy
    from romo_blender.body.layouts import load_layout
    raw = addon_module("take_store").capture_for_collection(coll)
    truth[~raw.visible] = -1
    LabelState = addon_module("label_state").LabelState
    state = LabelState(coll, load_layout("production"), raw, truth, np.where(raw.visible, 0.9, np.nan))
    state.rebuild(bpy.context)
    return LabelState


@pytest.fixture
def labelled_take(scene, tmp_path):
    """A take imported from C3D whose labels are the generator's truth (no network needed)."""
    coll, truth = import_synthetic_take(tmp_path, "truth", 240, 11)
    return coll, truth, truth_label(coll, truth)


@pytest.fixture(scope="session")
def posed_truth():
    """posed_truth(seed) -> (truth, skeleton, local R, global G, joint positions P) of a clean
    240-frame production take, made once per seed (the IK and solver tests' ground truth)."""
    import functools

    from romo_blender.body.rotations import rotvec_to_matrix
    from romo_blender.body.skeleton import forward_kinematics
    from romo_blender.solving.hybrid_ik import truth_skeleton
    from romo_blender.synth.takes import generate_take

    @functools.lru_cache(maxsize=None)
    def make(seed):
        tr = generate_take("production", n_frames=240, seed=seed, noise="clean").truth
        skel = truth_skeleton(tr)
        R = rotvec_to_matrix(tr["local_rotvecs"].astype(np.float64))
        G, P = forward_kinematics(R, skel.offsets, tr["joint_positions"][:, 0].astype(np.float64))
        return tr, skel, R, G, P
    return make
