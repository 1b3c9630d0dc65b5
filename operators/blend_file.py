"""A take's scene from results computed outside Blender (``process --blend``): the import
operator, then the label and solve writers, the scene's settings set to those used, saved.

Called through ``blender_session.addon_module``: the caller's core is another copy of
``romo_blender``, so it hands over names, dicts and arrays, never its own classes.
"""

import os

import bpy

from ..romo_blender.body.layouts import available_layouts, load_layout
from ..romo_blender.errors import RomoError
from .label_state import LabelState
from .settings import SOLVE_SETTINGS
from .solve import write_solve
from . import take_store
from .take_store import capture_for_collection, take_collection

# The tracklet settings a processed take's scene keeps (so Re-label uses the same thresholds).
TRACKLET_COPIED = ("lambda_fet", "th_pos", "th_fet", "q", "window")


def build_blend(c3d_path, blend_path, layout_name, tracklet: dict, solve: dict, null_threshold,
                labels, confidence, tracklet_ids, solved, allow_truncated=False, up_axis="auto"):
    """``tracklet`` / ``solve``: the fields of the TrackletParams and SolveParams used;
    ``solved``: a SolveResult or None; ``allow_truncated``: the take was read cut off."""
    layout = load_layout(layout_name)
    bpy.ops.wm.read_homefile(use_empty=True)
    if bpy.ops.romo.import_c3d(filepath=c3d_path, allow_truncated=allow_truncated, up_axis=up_axis) != {"FINISHED"}:
        raise RomoError("Blender import did not finish", c3d_path)
    take = take_collection(bpy.context)
    raw = capture_for_collection(take)
    settings = bpy.context.scene.romo  # so Re-label in the .blend uses the same settings
    if layout.name in available_layouts():
        settings.layout = layout.name
    else:
        settings.layout, settings.layout_file = "CUSTOM", os.path.abspath(layout_name)
    for name in TRACKLET_COPIED:
        setattr(settings, name, tracklet[name])
    settings.null_threshold = null_threshold
    for name in SOLVE_SETTINGS:
        setattr(settings, name, solve[name])
    state = LabelState(take, layout, raw, labels, confidence, None, tracklet_ids)
    state.rebuild(bpy.context)
    if solved is not None:
        write_solve(take, layout, solved)
    temp = take_store.temp_files_in_use()
    # zstd: the armature's keys are most of what is left in the file (12x smaller, 3 s at 5 minutes)
    bpy.ops.wm.save_as_mainfile(filepath=blend_path, compress=True)
    for path in temp - take_store.temp_files_in_use():  # their copies now lie beside the .blend
        os.remove(path)
