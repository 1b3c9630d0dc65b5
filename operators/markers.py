"""Marker objects of a take in one collection, animated in bulk (no bpy.ops).

Raw points become empties. Labelled markers become small spheres sharing one
mesh, with a material per body part, so Solid mode shows body / left hand /
right hand / unlabelled apart without touching the user's shading settings.
"""

import bpy
import numpy as np

from ..romo_blender.io.keyframes import point_keys, positions_by_point
from .fcurves import new_action_channels, write_fcurve

MARKER_SIZE = 0.0125  # metres: a 25 mm marker, visible without hiding the body
PART_COLOURS = {
    "body": (0.95, 0.55, 0.1, 1.0),
    "left_hand": (0.15, 0.45, 0.95, 1.0),
    "right_hand": (0.15, 0.8, 0.3, 1.0),
    "unlabelled": (0.5, 0.5, 0.5, 1.0),
}
UNSURE_COLOUR = (0.9, 0.1, 0.1, 1.0)


def ensure_collection(name: str, parent=None):
    coll = bpy.data.collections.new(name)
    (parent or bpy.context.scene.collection).children.link(coll)
    return coll


def part_material(part: str):
    name = f"RoMo {part.replace('_', ' ')}"
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.diffuse_color = PART_COLOURS.get(part, PART_COLOURS["unlabelled"])
    return mat


def marker_mesh(scale: float):
    """One low-poly sphere mesh shared by every labelled marker of this size."""
    name = f"RoMo marker {scale:g}"
    mesh = bpy.data.meshes.get(name)
    if mesh is None:
        import bmesh
        mesh = bpy.data.meshes.new(name)
        bm = bmesh.new()
        bmesh.ops.create_icosphere(bm, subdivisions=1, radius=MARKER_SIZE * scale)
        bm.to_mesh(mesh)
        bm.free()
        mesh.materials.append(part_material("unlabelled"))  # one slot, overridden per object
    return mesh


def new_marker_object(label: str, part: str = None, scale: float = 1.0):
    if part is None:
        obj = bpy.data.objects.new(label, None)
        obj.empty_display_type = "SPHERE"
        obj.empty_display_size = MARKER_SIZE * scale
        return obj
    obj = bpy.data.objects.new(label, marker_mesh(scale))
    obj.material_slots[0].link = "OBJECT"
    obj.material_slots[0].material = part_material(part)
    obj["romo_part"] = part
    return obj


def animate_marker(obj, keys, action_name: str, group: str):
    fcurves = new_action_channels(obj, action_name)
    for axis in range(3):
        write_fcurve(fcurves, "location", axis, keys.frames, keys.location[:, axis], group)
    for path in ("hide_viewport", "hide_render"):
        write_fcurve(fcurves, path, 0, keys.hide_frames, keys.hide_values, group, "CONSTANT")
    return fcurves


def animate_unsure(obj, fcurves, frames, unsure, part, group):
    """Object colour keyed part colour / UNSURE_COLOUR where the label is unsure, stepped:
    visible in Solid mode with Viewport Shading > Color: Object."""
    base = np.array(PART_COLOURS.get(part, PART_COLOURS["unlabelled"]), dtype=np.float32)
    obj.color = base
    changes = np.flatnonzero(np.diff(unsure.astype(np.int8))) + 1
    idx = np.concatenate([[0], changes]) if len(unsure) else np.zeros(0, np.int64)
    if not unsure.any():
        return
    colours = np.where(unsure[idx, None], np.array(UNSURE_COLOUR, np.float32), base)
    for k in range(4):
        write_fcurve(fcurves, "color", k, frames[idx], colours[:, k], group, "CONSTANT")


def create_markers(capture, collection, frames, scale=1.0, progress=None, parts=None, unsure=None):
    """One animated object per capture column, in column order.

    parts: None for raw empties, else the body part of each column (labelled spheres).
    unsure: optional bool [frames, columns], frames whose label is unsure (coloured).
    """
    objects = []
    visible = np.ascontiguousarray(capture.visible.T)
    by_point = positions_by_point(capture)
    for col in range(capture.n_points):
        label = capture.labels[col] or f"*{col}"
        obj = new_marker_object(label, None if parts is None else parts[col], scale)
        obj["romo_column"] = int(col)
        obj["romo_label"] = label
        if capture.subjects[col]:
            obj["romo_subject"] = capture.subjects[col]
        collection.objects.link(obj)
        keys = point_keys(capture, col, frames, scale, visible, by_point)
        fcurves = animate_marker(obj, keys, f"{collection.name}|{label}", label)
        if unsure is not None and parts is not None:
            animate_unsure(obj, fcurves, frames, unsure[:, col], parts[col], label)
        objects.append(obj)
        if progress is not None:
            progress(col + 1)
    return objects
