"""Bulk fcurve writing that works on Blender 4.2 (legacy action fcurves) and
4.4+/5.0 (slotted actions with layers, strips and channelbags)."""

import bpy
import numpy as np

from ..romo_blender.io.keyframes import interleave

INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


def new_action_channels(owner, name: str):
    """Give ``owner`` (an Object) a fresh action; return the fcurve collection to fill."""
    action = bpy.data.actions.new(name)
    owner.animation_data_create()
    owner.animation_data.action = action
    if hasattr(action, "slots") and hasattr(action, "layers"):
        slot = owner.animation_data.action_slot
        if slot is None:
            slot = action.slots.new(id_type=owner.id_type, name=owner.name)
            owner.animation_data.action_slot = slot
        layer = action.layers[0] if action.layers else action.layers.new("Layer")
        strip = layer.strips[0] if layer.strips else layer.strips.new(type="KEYFRAME")
        return strip.channelbag(slot, ensure=True).fcurves
    return action.fcurves


def _new_fcurve(fcurves, data_path, index, group):
    if not group:
        return fcurves.new(data_path, index=index)
    try:  # 4.4+ channelbags call the group group_name; 4.2's action.fcurves action_group
        return fcurves.new(data_path, index=index, group_name=group)
    except TypeError:
        return fcurves.new(data_path, index=index, action_group=group)


def write_fcurve(fcurves, data_path: str, index: int, frames: np.ndarray, values: np.ndarray,
                 group: str = "", interpolation: str = "LINEAR"):
    """One fcurve from arrays: keyframe_points.add + foreach_set, never keyframe_insert.

    Keys come sorted and LINEAR or CONSTANT, which evaluate without handles, so
    fcurve.update() (a re-sort and handle pass costing a third of an import) is
    skipped; the Graph Editor recalculates handles of keys an artist edits.
    """
    fc = _new_fcurve(fcurves, data_path, index, group)
    n = len(frames)
    if n == 0:
        return fc
    points = fc.keyframe_points
    points.add(n)
    points.foreach_set("co", interleave(frames, values))
    points.foreach_set("interpolation", np.full(n, INTERPOLATION[interpolation], dtype=np.int32))
    return fc
