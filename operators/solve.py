"""Solve: the take's labelled markers (as they are now in Blender, fixes included)
-> an armature with baked root location and bone quaternions.

Re-solving updates the same armature object in place (its bones are rebuilt
from the new skeleton and its action replaced), so anything the artist hung on
it stays attached. Cancelled, nothing changes; done, it is one undo step.
"""

import json

import bpy

from ..romo_blender.body.rig import pose_channels, rig_from_skeleton
from ..romo_blender.solving.solve import solve_capture
from ..romo_blender.solving.take_summary import solve_summary
from .armature import bake_pose, build_armature, rebuild_bones
from .jobs import JobOperator, threaded
from .subject import labelled_markers, scene_subject
from .take_store import stage_collection, store_array, take_collection, take_frames


def write_solve(take, layout, result):
    """Armature + bake for a solve result; returns a one-line summary."""
    bones = rig_from_skeleton(result.skeleton)
    loc, quats = pose_channels(bones, result.root_translation, result.local_rot)
    frames = take_frames(take, result.n_frames)
    scale = take.get("romo_scale", 1.0)
    coll = stage_collection(take, "solved")
    existing = next((o for o in coll.objects if o.type == "ARMATURE"), None)
    if existing is None:
        obj = build_armature(f"{take.name}_skeleton", bones, coll, scale)
    else:
        obj = rebuild_bones(existing, bones, scale)
    bake_pose(obj, bones, frames, loc, quats, scale, action_name=f"{take.name}|solve")
    obj["romo_layout"] = layout.name
    numbers = solve_summary(result, layout)
    if result.filled is not None:  # for the quality report
        store_array(take, "filled", result.filled)
        take["romo_solve_summary"] = json.dumps(numbers)
    residual = numbers["marker_residual_mm"]
    outliers = numbers["outlier_samples"]
    subject = " on the subject's calibration" if result.marker_offsets is not None else ""
    return (f"Solved {result.n_frames} frames{subject}: armature '{obj.name}', mean marker residual "
            f"{residual if residual is not None else float('nan'):.1f} mm, {numbers['filled_samples']} samples "
            "gap-filled" + (f", {outliers} left out as likely mislabels (check them in the label list)"
                            if outliers else "") + (f"; {numbers['solve_note']}" if numbers["solve_note"] else "")
            + (f"; solved by the '{numbers['solver']}' placement solver" if numbers["solver"] not in ("shipped", "given")
               else ""))


class SolveJob(JobOperator):
    """The solve step's work (kept apart from the registered class, like LabelJob)."""

    def prepare(self, context):
        self._take = take_collection(context)
        self._layout, self._markers = labelled_markers(self._take)
        self._params = context.scene.romo.solve_params()
        self._subject = scene_subject(context, self._layout)  # a bad subject file: one report line
        self._placement = context.scene.romo.placement or "auto"  # the solver's too (solver_choice)

    def job(self, context):
        # a cancel stops the worker at the next stage boundary, before any Blender data
        return threaded(solve_capture, self._markers, self._layout, self._params, subject=self._subject,
                        placement=self._placement)

    def apply(self, context, result):
        return write_solve(self._take, self._layout, result)


class ROMO_OT_solve(SolveJob, bpy.types.Operator):
    """Solve the take's labelled markers to a skeleton and bake its animation"""

    bl_idname = "romo.solve"
    bl_label = "Solve"
    bl_options = {"REGISTER", "UNDO"}


CLASSES = (ROMO_OT_solve,)
