"""Label: the take's raw points -> labelled markers (one per layout marker) + unlabelled.

The raw collection is never touched. A new run replaces the previous labelled
and unlabelled collections; the whole step is one undo step and, cancelled,
changes nothing (Blender data is created only once the networks are done).
"Re-label with my fixes" runs the tracklet labelling again with the artist's
corrections as hard constraints.
"""

import json

import bpy
import numpy as np

from ..romo_blender.body.layouts import load_layout
from ..romo_blender.errors import RomoError
from ..romo_blender.labelling.labelled_take import drop_unsure
from ..romo_blender.labelling.networks import FINGERLESS_NOTE, label_capture
from .jobs import JobOperator, threaded
from .label_state import LabelState
from .take_store import capture_for_collection, take_collection


def summary(state, labelled, what="Labelled"):
    found = np.isfinite(labelled.markers.positions[..., 0]).mean()
    return (f"{what} '{state.take.name}', {state.raw.n_frames} frames, layout '{state.layout.name}': markers present "
            f"{100 * found:.1f}% of samples, {labelled.unlabelled.n_points} unlabelled trajectories")


class LabelJob(JobOperator):
    """Shared by Label and Re-label (registered operator classes must not subclass each other)."""

    bl_options = {"REGISTER", "UNDO"}

    def fixes(self):
        return None

    def prepare(self, context):
        settings = context.scene.romo
        self._take = take_collection(context)
        self._layout = load_layout(settings.layout_name())
        self._params = settings.tracklet_params()
        self._raw = capture_for_collection(self._take)
        if self._raw.n_points == 0:
            raise RomoError(f"take '{self._take.name}' has no points to label")
        self._fixes = self.fixes()
        self._null_threshold = settings.null_threshold

    def job(self, context):
        return threaded(label_capture, self._raw, self._layout, per_frame=self.per_frame,
                        tracklet_params=self._params, fixes=self._fixes)

    def apply(self, context, result):
        labels = drop_unsure(result.labels, result.confidence, self._null_threshold)
        state = LabelState(self._take, self._layout, self._raw, labels, result.confidence,
                           self._fixes, result.tracklet_ids)
        message = summary(state, state.rebuild(context), self.bl_label)
        # The take check's swaps, shown first in Review & Fix; Ctrl+Z undoes them with the step.
        self._take["romo_take_swaps"] = json.dumps([vars(s) for s in result.take_swaps])
        self._take["romo_take_swaps_shown"] = 0  # Next Problem shows them first
        self._take["romo_hands"] = int(result.hands)  # 0: no finger markers, the report says so
        if not result.hands:
            self.report({"WARNING"}, f"{self._take.name}: {FINGERLESS_NOTE}")
        for swap in result.take_swaps:
            check = "Absent Check" if swap.kind == "absent" else "Take Check"
            self.report({"WARNING"}, f"{self._take.name}: {swap.message()} (Ctrl+Z undoes; "
                                     f"turn off {check} to keep the labels)")
        return message


class ROMO_OT_label(LabelJob, bpy.types.Operator):
    """Label the active take's raw points with the RoMo networks and tracklets"""

    bl_idname = "romo.label"
    bl_label = "Label"

    per_frame: bpy.props.BoolProperty(
        name="Per Frame Only", default=False,
        description="Skip tracklets: label each frame on its own (for comparison)")


class ROMO_OT_relabel(LabelJob, bpy.types.Operator):
    """Label the take again through tracklets, keeping every correction you made as a hard constraint"""

    bl_idname = "romo.relabel"
    bl_label = "Re-label with my fixes"
    per_frame = False  # fixes spread through tracklets only

    def fixes(self):
        state = LabelState.load(self._take)
        if state.layout.name != self._layout.name:
            raise RomoError(f"the fixes were made with layout '{state.layout.name}', "
                            f"not '{self._layout.name}'")
        return state.fixes


CLASSES = (ROMO_OT_label, ROMO_OT_relabel)
