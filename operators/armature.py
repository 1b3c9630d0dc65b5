"""Builds an armature from a rig (romo_blender.rig) and bakes pose channels in bulk."""

import bpy
from mathutils import Matrix, Vector

from .fcurves import new_action_channels, write_fcurve


def build_armature(name: str, bones, collection, scale: float = 1.0):
    """A new armature object with one bone per rig bone; rest frames exactly the rig's."""
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    collection.objects.link(obj)
    view_layer = bpy.context.view_layer
    previous = view_layer.objects.active
    view_layer.objects.active = obj
    # One mode switch for the whole skeleton: edit bones exist only in edit mode.
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        _add_edit_bones(arm, bones, scale)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = previous
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return obj


def _add_edit_bones(arm, bones, scale):
    edit = []
    for b in bones:
        eb = arm.edit_bones.new(b.name)
        eb.head = Vector(b.head * scale)
        eb.tail = Vector(b.tail * scale)
        eb.align_roll(Vector(b.frame[:, 2]))
        edit.append(eb)
    for eb, b in zip(edit, bones):
        if b.parent >= 0:
            eb.parent = edit[b.parent]


def bake_pose(obj, bones, frames, root_location, quaternions, scale: float = 1.0, action_name=None):
    """Root location and every bone's quaternion as keys on every frame (foreach_set)."""
    fcurves = new_action_channels(obj, action_name or f"{obj.name}|solve")
    root = bones[0].name
    for axis in range(3):
        write_fcurve(fcurves, f'pose.bones["{root}"].location', axis, frames,
                     root_location[:, axis] * scale, root)
    for j, b in enumerate(bones):
        path = f'pose.bones["{b.name}"].rotation_quaternion'
        for k in range(4):
            write_fcurve(fcurves, path, k, frames, quaternions[:, j, k], b.name)
    return fcurves


def bone_world_heads(obj):
    """{bone: world head} at the current frame, for checks."""
    return {pb.name: obj.matrix_world @ pb.head for pb in obj.pose.bones}


def bone_rest_matrix(obj, name) -> Matrix:
    return obj.data.bones[name].matrix_local.to_3x3()


def rebuild_bones(obj, bones, scale: float = 1.0):
    """Replace an armature's bones with a new skeleton's, keeping the object itself."""
    arm = obj.data
    view_layer = bpy.context.view_layer
    previous = view_layer.objects.active
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for eb in list(arm.edit_bones):
            arm.edit_bones.remove(eb)
        _add_edit_bones(arm, bones, scale)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = previous
    old = obj.animation_data.action if obj.animation_data else None
    if old is not None:
        obj.animation_data.action = None
        if old.users == 0:
            bpy.data.actions.remove(old)
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return obj
