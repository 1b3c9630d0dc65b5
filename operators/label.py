"""Label: the take's raw points -> labelled markers (one per layout marker) + unlabelled.

The raw collection is never touched. A new run replaces the previous labelled
and unlabelled collections; the whole step is one undo step and, cancelled,
changes nothing (Blender data is created only once the networks are done).
"""

import bpy
import numpy as np

from ..romo_blender.errors import RomoError
from ..romo_blender.labelled_take import assemble
from ..romo_blender.labelling import label_capture
from ..romo_blender.layouts import load_layout
from .jobs import JobOperator, threaded
from .markers import create_markers
from .take_store import capture_for_collection, stage_collection, store_array, take_collection


def clear_stage(take, role):
    coll = stage_collection(take, role, create=False)
    if coll is None:
        return
    for obj in list(coll.objects):
        action = obj.animation_data.action if obj.animation_data else None
        bpy.data.objects.remove(obj)
        if action is not None and action.users == 0:
            bpy.data.actions.remove(action)
    bpy.data.collections.remove(coll)


def write_labelled(context, take, layout, raw, result):
    """Blender data for a labelling result; returns a one-line summary."""
    labelled = assemble(raw, result.labels, layout.names, result.confidence)
    frames = take["romo_first_frame"] + np.arange(raw.n_frames, dtype=np.float32) * take["romo_frame_step"]
    scale = take.get("romo_scale", 1.0)
    for role in ("labelled", "unlabelled"):
        clear_stage(take, role)
    parts = [layout.parts[i] for i in range(layout.n_markers)]
    coll = stage_collection(take, "labelled")
    create_markers(labelled.markers, coll, frames, scale, parts=parts)
    rest = stage_collection(take, "unlabelled")
    create_markers(labelled.unlabelled, rest, frames, scale, parts=["unlabelled"] * labelled.unlabelled.n_points)
    take["romo_layout"] = layout.name
    store_array(take, "labels", result.labels)
    store_array(take, "confidence", result.confidence)
    found = np.isfinite(labelled.markers.positions[..., 0]).mean()
    return (f"Labelled {raw.n_frames} frames with '{layout.name}': markers present {100 * found:.1f}% "
            f"of samples, {labelled.unlabelled.n_points} unlabelled trajectories")


class ROMO_OT_label(JobOperator, bpy.types.Operator):
    """Label the active take's raw points with the RoMo networks and tracklets"""

    bl_idname = "romo.label"
    bl_label = "Label"
    bl_options = {"REGISTER", "UNDO"}

    per_frame: bpy.props.BoolProperty(
        name="Per Frame Only", default=False,
        description="Skip tracklets: label each frame on its own (for comparison)")

    def prepare(self, context):
        settings = context.scene.romo
        self._take = take_collection(context)
        self._layout = load_layout(settings.layout_name())
        self._params = settings.tracklet_params()
        self._raw = capture_for_collection(self._take)
        if self._raw.n_points == 0:
            raise RomoError(f"take '{self._take.name}' has no points to label")

    def job(self, context):
        return threaded(label_capture, self._raw, self._layout, per_frame=self.per_frame,
                        tracklet_params=self._params)

    def apply(self, context, result):
        return write_labelled(context, self._take, self._layout, self._raw, result)


CLASSES = (ROMO_OT_label,)
