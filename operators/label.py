"""Label: the take's raw points -> labelled markers (one per layout marker) + unlabelled.

The raw collection is never touched. A new run replaces the previous labelled
and unlabelled collections; the whole step is one undo step and, cancelled,
changes nothing (Blender data is created only once the networks are done).
"Re-label with my fixes" runs the tracklet labelling again with the artist's
corrections as hard constraints. With a subject file set (the Subject panel), the labels
are then checked against the performer's calibration (pipeline.final_labels), the fixes kept.
"""

import json

import bpy
import numpy as np

from ..romo_blender.body.layouts import load_layout
from ..romo_blender.errors import RomoError
from ..romo_blender.labelling.networks import FINGERLESS_NOTE, label_capture
from ..romo_blender.labelling.placement_variants import rom_hint, variant_note
from ..romo_blender.pipeline import final_labels
from ..romo_blender.tracking.take_check import check_messages
from .jobs import JobOperator, threaded
from .label_state import LabelState
from .subject import scene_subject
from .take_store import capture_for_collection, take_collection


def label_and_check(raw, layout, per_frame, tracklet_params, fixes, null_threshold, subject, solve_params,
                    placement="auto", progress=None, rom=False):
    """The networks and tracklets, then (pipeline.final_labels) unsure labels dropped and, with
    a subject, the check against it: (LabelResult, labels, confidence, relabelled samples)."""
    result = label_capture(raw, layout, per_frame=per_frame, tracklet_params=tracklet_params, fixes=fixes,
                           progress=progress, placement=placement, rom=rom)
    labels, confidence, _, changed = final_labels(raw, result, layout, null_threshold, subject, solve_params,
                                                  fixes=fixes, progress=progress)
    return result, labels, confidence, changed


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
        # '' where the stored choice is a variant the layout chosen since lacks: Auto then
        self._placement = settings.placement or "auto"
        self._rom = settings.rom_take
        self._subject = scene_subject(context, self._layout)  # a bad subject file: one report line
        self._solve_params = settings.solve_params()

    def job(self, context):
        return threaded(label_and_check, self._raw, self._layout, self.per_frame, self._params, self._fixes,
                        self._null_threshold, self._subject, self._solve_params, self._placement, rom=self._rom)

    def apply(self, context, job_result):
        result, labels, confidence, changed = job_result
        state = LabelState(self._take, self._layout, self._raw, labels, confidence,
                           self._fixes, result.tracklet_ids)
        message = summary(state, state.rebuild(context), self.bl_label)
        if self._subject is not None:
            message += f"; checked against subject '{self._subject.name}': {changed} samples relabelled"
        # The take check's swaps, shown first in Review & Fix; Ctrl+Z undoes them with the step.
        self._take["romo_take_swaps"] = json.dumps([vars(s) for s in result.take_swaps])
        self._take["romo_take_swaps_shown"] = 0  # Next Problem shows them first
        self._take["romo_hands"] = int(result.hands)  # 0: no finger markers, the report says so
        if not result.hands:
            self.report({"WARNING"}, f"{self._take.name}: {FINGERLESS_NOTE}")
        # another lab's placement: which networks labelled the take goes in the report too
        self._take["romo_placement"] = variant_note(result.placement)
        if self._take["romo_placement"]:
            self.report({"INFO"}, f"{self._take.name}: {self._take['romo_placement']}")
        # a ROM labelled as a performance take: Calibrate from this take says so
        self._take["romo_rom_hint"] = rom_hint(result.placement)
        for kind, text in check_messages(result.take_swaps):
            check = {"absent": "Absent Check", "filled": "Fill Empty Labels", "contested": "Fill Empty Labels",
                     "segment": "Segment Check"}.get(kind, "Take Check")
            self.report({"WARNING"}, f"{self._take.name}: {text} (Ctrl+Z undoes; "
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
