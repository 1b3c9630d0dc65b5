"""Creates the marker empties of a capture in one collection (no bpy.ops)."""

import bpy

from ..romo_blender.keyframes import point_keys
from .fcurves import new_action_channels, write_fcurve

MARKER_SIZE = 0.0125  # metres: a 25 mm marker, visible without hiding the body


def ensure_collection(name: str, parent=None):
    coll = bpy.data.collections.new(name)
    (parent or bpy.context.scene.collection).children.link(coll)
    return coll


def create_marker_empties(capture, collection, frames, scale=1.0, progress=None, columns=None):
    """One animated empty per capture column; returns the objects in column order."""
    objects = []
    columns = range(capture.n_points) if columns is None else columns
    visible = capture.visible
    for n, col in enumerate(columns):
        label = capture.labels[col] or f"*{col}"
        obj = bpy.data.objects.new(label, None)
        obj.empty_display_type = "SPHERE"
        obj.empty_display_size = MARKER_SIZE * scale
        obj["romo_column"] = int(col)
        obj["romo_label"] = label
        if capture.subjects[col]:
            obj["romo_subject"] = capture.subjects[col]
        collection.objects.link(obj)
        keys = point_keys(capture, col, frames, scale, visible)
        fcurves = new_action_channels(obj, f"{collection.name}|{label}")
        for axis in range(3):
            write_fcurve(fcurves, "location", axis, keys.frames, keys.location[:, axis], label)
        for path in ("hide_viewport", "hide_render"):
            write_fcurve(fcurves, path, 0, keys.hide_frames, keys.hide_values, label, "CONSTANT")
        objects.append(obj)
        if progress is not None:
            progress(n + 1)
    return objects
