"""The take's quality report from the sidebar: the timeline PNG, loaded as an image
("RoMo quality <take>") to look at in an Image Editor, the HTML report, opened in the web
browser (in background mode only its path is reported), and the JSON numbers."""

import json
import os
import pathlib

import bpy

from ..romo_blender.constants import UNSURE
from ..romo_blender.errors import RomoError
from ..romo_blender.io.atomic_files import atomic_open
from ..romo_blender.io.quality_report import take_quality
from ..romo_blender.io.report_html import write_report_html
from ..romo_blender.io.timeline_png import write_timeline_png
from ..romo_blender.labelling.labelled_take import assemble
from ..romo_blender.solving.take_summary import labelling_summary, take_warnings
from ..romo_blender.tracking.take_check import TakeSwap
from .label_state import active_state
from .take_store import cache_dir, load_array


def solved_arrays(take, shape):
    """The last solve's filled samples and numbers (solve.write_solve), or (None, {}) when the
    take is not solved or was solved from an older labelling."""
    try:
        filled = load_array(take, "filled") if take.get("romo_filled") else None
    except RomoError:
        filled = None
    if filled is None or filled.shape != shape:
        return None, {}
    try:
        return filled, json.loads(take.get("romo_solve_summary", "{}"))
    except ValueError:
        return filled, {}


def report_summary(state, labelled, solve_numbers) -> dict:
    """The take-level numbers of the report, as ``process`` writes them."""
    take = state.take
    try:
        swaps = json.loads(take.get("romo_take_swaps", "[]"))
    except ValueError:
        swaps = []
    source = take.get("romo_source", take.name)
    return {"take": take.name, "input": source, "frames": state.raw.n_frames, "frame_rate": state.raw.frame_rate,
            "layout": state.layout.name, **labelling_summary(labelled), "take_swaps": swaps,
            "warnings": take_warnings(source, state.raw, [TakeSwap(**s) for s in swaps], state.layout,
                                      bool(take.get("romo_hands", 1)), str(take.get("romo_placement", ""))),
            **solve_numbers}


class ROMO_OT_show_report(bpy.types.Operator):
    """Write the take's quality report (gaps, fills, unsure spans per marker): load its timeline image and open the HTML report"""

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
        filled, solve_numbers = solved_arrays(take, present.shape)
        shown = present if filled is None else present | filled
        quality = take_quality(take.name, state.layout, shown, filled, labelled.confidence, UNSURE,
                               state.raw.frame_rate, take.get("romo_first_frame", 1.0),
                               take.get("romo_frame_step", 1.0))
        summary = report_summary(state, labelled, solve_numbers)
        folder = cache_dir()
        os.makedirs(folder, exist_ok=True)
        base = os.path.join(folder, bpy.path.clean_name(take.name))
        if not bpy.data.filepath:  # the temp folder is every unsaved session's: this one's name
            base += f"_{os.getpid()}"
        png, html = f"{base}_quality.png", f"{base}_report.html"
        try:
            write_timeline_png(png, quality)
            write_report_html(html, quality, summary)
            with atomic_open(f"{base}_quality.json", "w") as fh:
                json.dump({**summary, "quality": quality.numbers}, fh, indent=2)
        except OSError as exc:
            self.report({"ERROR"}, f"cannot write the report in {folder} ({exc.strerror or exc})")
            return {"CANCELLED"}
        name = f"RoMo quality {take.name}"
        old = bpy.data.images.get(name)
        if old is not None:
            bpy.data.images.remove(old)
        bpy.data.images.load(png).name = name
        if not bpy.app.background:
            bpy.ops.wm.url_open(url=pathlib.Path(html).resolve().as_uri())
        worst = ", ".join(quality.numbers["worst_markers"][:3]) or "none"
        self.report({"INFO"}, f"Report written to {html} (timeline image '{name}'); worst markers: {worst}")
        return {"FINISHED"}


CLASSES = (ROMO_OT_show_report,)
