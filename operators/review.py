"""Review & Fix: the artist's label corrections, as Vicon, Motive and QTM users know them.

Each operator edits the take's label arrays through romo_blender.label_edits
(recording the decision as a fix), then rebuilds the labelled markers. All are
one undo step each; "Re-label with my fixes" (label.py) spreads the fixes.
"""

import bpy
from bpy.props import EnumProperty, StringProperty

from ..romo_blender.constants import UNSURE
from ..romo_blender.errors import RomoError
from ..romo_blender.labelling import label_edits
from ..romo_blender.tracking.take_check import TakeSwap
from .label_state import LabelState, active_state
from .take_store import take_collection

MODES = [("WHOLE", "Whole", "The marker's whole tracklet (or unbroken stretch)"),
         ("FORWARD", "Forward", "From the current frame to the end of its stretch"),
         ("BACKWARD", "Backward", "From the start of its stretch to the current frame")]


def point_of(obj, state, t):
    """The raw column this marker object shows at take frame t."""
    if "romo_raw_column" in obj:
        col = int(obj["romo_raw_column"])
    else:
        name = obj.get("romo_label", obj.name)
        if name not in state.layout.names:
            raise RomoError(f"'{obj.name}' is not a labelled or unlabelled marker of this take")
        col = label_edits.column_of(state.labels, t, state.layout.names.index(name))
    if col < 0 or not state.raw.visible[t, col]:
        raise RomoError(f"'{obj.name}' is not seen at frame {t + state.raw.first_frame}")
    return col


class ReviewOperator:
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            state = LabelState.load(take_collection(context))
            t = state.frame_index(context.scene.frame_current)
            message = self.edit(context, state, t)
            state.rebuild(context)
        except RomoError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, message)
        return {"FINISHED"}

    def active(self, context):
        obj = context.active_object
        if obj is None:
            raise RomoError("select a marker first")
        return obj


def label_index(state, name):
    if name not in state.layout.names:
        raise RomoError(f"'{name}' is not a label of layout '{state.layout.name}'")
    return state.layout.names.index(name)


def assign_to(state, obj, t, label, mode):
    col = point_of(obj, state, t)
    frames = label_edits.span(state.raw.visible, t, col, mode, state.tracklet_ids)
    state.labels, state.fixes = label_edits.assign(state.labels, state.fixes, state.raw.visible,
                                                   col, label, frames)
    return int(frames.sum())


class ROMO_OT_assign_label(ReviewOperator, bpy.types.Operator):
    """Give the active marker a label: its whole tracklet, or forward / backward from this frame"""

    bl_idname = "romo.assign_label"
    bl_label = "Assign Label"
    label: StringProperty(name="Label", description="Layout marker name to assign")
    mode: EnumProperty(name="Span", items=MODES, default="WHOLE")

    def edit(self, context, state, t):
        obj = self.active(context)
        n = assign_to(state, obj, t, label_index(state, self.label), self.mode)
        return f"'{obj.name}' is {self.label} on {n} frames"


class ROMO_OT_unlabel(ReviewOperator, bpy.types.Operator):
    """Make the selected markers unlabelled (whole tracklet, or forward / backward)"""

    bl_idname = "romo.unlabel"
    bl_label = "Unlabel"
    mode: EnumProperty(name="Span", items=MODES, default="WHOLE")

    def edit(self, context, state, t):
        objs = list(context.selected_objects) or [self.active(context)]
        n = sum(assign_to(state, obj, t, -1, self.mode) for obj in objs)
        return f"Unlabelled {len(objs)} marker(s), {n} samples"


class ROMO_OT_swap_labels(ReviewOperator, bpy.types.Operator):
    """Swap the labels of the two selected markers from the current frame on"""

    bl_idname = "romo.swap_labels"
    bl_label = "Swap Labels"

    def edit(self, context, state, t):
        objs = [o for o in context.selected_objects if o.get("romo_label") in state.layout.names]
        if len(objs) != 2:
            raise RomoError(f"select exactly two labelled markers to swap (got {len(objs)})")
        a, b = (label_index(state, o["romo_label"]) for o in objs)
        state.labels, state.fixes = label_edits.swap(state.labels, state.fixes, state.raw.visible, a, b, t)
        return f"Swapped {objs[0]['romo_label']} and {objs[1]['romo_label']} from frame {context.scene.frame_current}"


class ROMO_OT_quick_label(ReviewOperator, bpy.types.Operator):
    """Quick-label mode: give the active marker the current quick label, then advance to the next label"""

    bl_idname = "romo.quick_label"
    bl_label = "Quick Label"

    def edit(self, context, state, t):
        settings = context.scene.romo
        idx = settings.quick_label_index % state.layout.n_markers
        name = state.layout.names[idx]
        obj = self.active(context)
        assign_to(state, obj, t, idx, "WHOLE")
        settings.quick_label_index = (idx + 1) % state.layout.n_markers
        return f"'{obj.name}' is {name}; next: {state.layout.names[settings.quick_label_index]}"


class ROMO_OT_next_problem(bpy.types.Operator):
    """Jump to the next frame where the chosen label is missing or unsure; the take check's
    whole-take swaps come first, one per press"""

    bl_idname = "romo.next_problem"
    bl_label = "Next Problem"
    bl_options = {"REGISTER"}

    def show_take_swap(self, context, state) -> bool:
        """Select the next take-check swap not yet shown and go to its first frame."""
        import json
        take = state.take
        try:
            swaps = json.loads(take.get("romo_take_swaps", "[]"))
        except ValueError:
            return False
        shown = int(take.get("romo_take_swaps_shown", 0))
        if shown >= len(swaps):
            return False
        swap = swaps[shown]
        take["romo_take_swaps_shown"] = shown + 1
        names = [item.name for item in context.scene.romo.label_items]
        if swap["a"] in names:
            context.scene.romo.label_index = names.index(swap["a"])
        seen = (state.labels == state.layout.names.index(swap["a"])).any(1)
        if seen.any():
            context.scene.frame_set(int(round(state.frames()[int(seen.argmax())])))
        self.report({"WARNING"}, f"Take-level check: {TakeSwap(**swap).message()}; "
                                 f"check them ({shown + 1} of {len(swaps)})")
        return True

    def execute(self, context):
        state = active_state(self, context)
        if state is None:
            return {"CANCELLED"}
        settings = context.scene.romo
        if not settings.label_items:
            state.update_list(context.scene)
        if self.show_take_swap(context, state):
            return {"FINISHED"}
        name = settings.label_items[min(settings.label_index, len(settings.label_items) - 1)].name
        stats = label_edits.label_stats(state.labels, state.confidence, state.layout.names, UNSURE)
        s = stats[state.layout.names.index(name)]
        t = label_edits.next_problem(s, state.frame_index(context.scene.frame_current))
        if t < 0:
            self.report({"INFO"}, f"{name}: no problems")
            return {"CANCELLED"}
        context.scene.frame_set(int(round(state.frames()[t])))
        return {"FINISHED"}


CLASSES = (ROMO_OT_assign_label, ROMO_OT_unlabel, ROMO_OT_swap_labels, ROMO_OT_quick_label,
           ROMO_OT_next_problem)
