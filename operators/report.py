"""The take's quality report from the sidebar: JSON numbers and the timeline PNG,
loaded as an image ("RoMo quality <take>") to look at in an Image Editor."""

import json
import os

import bpy

from ..romo_blender.constants import UNSURE
from ..romo_blender.io.atomic_files import atomic_open
from ..romo_blender.errors import RomoError
from ..romo_blender.io.quality_report import take_report, write_report_png
from ..romo_blender.labelling.labelled_take import assemble
from .label_state import active_state
from .take_store import cache_dir, load_array


class ROMO_OT_show_report(bpy.types.Operator):
    """Write the take's quality report (gaps, fills, unsure spans per marker) and load its timeline image"""

    bl_idname = "romo.show_report"
    bl_label = "Quality Report"
    bl_options = {"REGISTER"}

    def execute(self, context):
        state = active_state(self, context)
        if state is None:
            return {"CANCELLED"}
        take = state.take
        labelled = assemble(state.raw, state.labels, state.layout.names, state.confidence)
        present = labelled.markers.visible
        try:
            filled = load_array(take, "filled") if take.get("romo_filled") else None
        except RomoError:
            filled = None
        if filled is not None and filled.shape != present.shape:
            filled = None  # from a solve of an older labelling
        shown = present if filled is None else present | filled
        folder = cache_dir()
        os.makedirs(folder, exist_ok=True)
        png = os.path.join(folder, f"{bpy.path.clean_name(take.name)}_quality.png")
        write_report_png(png, shown, filled, labelled.confidence, UNSURE)
        report = take_report(state.layout.names, shown, filled, labelled.confidence, UNSURE,
                             state.raw.frame_rate)
        with atomic_open(png[:-4] + ".json", "w") as fh:
            json.dump(report, fh, indent=2)
        name = f"RoMo quality {take.name}"
        old = bpy.data.images.get(name)
        if old is not None:
            bpy.data.images.remove(old)
        bpy.data.images.load(png).name = name
        worst = ", ".join(report["worst_markers"][:3])
        self.report({"INFO"}, f"Report written to {png} (image '{name}'); worst markers: {worst}")
        return {"FINISHED"}


CLASSES = (ROMO_OT_show_report,)
