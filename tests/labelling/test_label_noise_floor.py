"""tools/label_noise_floor.py turns every frame's heading by its yaw draws and puts it back."""

import importlib.util
import os

import numpy as np

from romo_blender.constants import REPO_ROOT


def _tool():
    spec = importlib.util.spec_from_file_location("label_noise_floor", os.path.join(REPO_ROOT, "tools", "label_noise_floor.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_yaw_draws_turn_the_headings_by_their_sd_and_are_undone():
    from romo_blender.body.layouts import load_layout
    from romo_blender.labelling import networks
    from romo_blender.synth.takes import generate_take
    tool = _tool()
    layout = load_layout("production")
    raw = generate_take("production", n_frames=120, seed=3, noise="production").capture
    before = networks.label_capture(raw, layout, per_frame=True).heading
    with tool.turned(2.0, 1):
        turned = networks.label_capture(raw, layout, per_frame=True).heading
    again = networks.label_capture(raw, layout, per_frame=True).heading
    np.testing.assert_array_equal(again, before)  # the alignment is put back
    rel = np.einsum("tji,tjk->tik", before, turned)  # before^T turned: a yaw where the draw held
    yaw = np.degrees(np.arctan2(rel[:, 1, 0], rel[:, 0, 0]))
    assert 1.0 < np.std(yaw) < 3.0 and np.abs(rel[:, 2, 2] - 1).max() < 1e-3
