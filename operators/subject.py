"""Calibrate from this take: the active take's labelled markers (a range-of-motion take)
measured into a subject file, which the scene's Subject setting then points at, so Solve
and Process File solve every take of the session on that performer."""

import os

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from ..romo_blender.body.layouts import load_layout
from ..romo_blender.errors import RomoError
from ..romo_blender.io.subject_file import load_subject, save_subject
from ..romo_blender.solving.calibration import calibrate
from .export_c3d import stage_capture
from .jobs import JobOperator, threaded
from .take_store import capture_for_collection, take_collection


def labelled_markers(take):
    """(layout, labelled capture) of a labelled take, or a RomoError saying what is missing
    (the Solve step's checks)."""
    name = take.get("romo_layout")
    if not name:
        raise RomoError(f"take '{take.name}' is not labelled yet (press Label first)")
    layout = load_layout(take.get("romo_layout_path") or name)
    markers = stage_capture(take, "labelled", capture_for_collection(take))
    if markers is None or markers.n_points == 0:
        raise RomoError(f"take '{take.name}' has no labelled markers")
    return layout, markers


def scene_subject(context, layout):
    """The scene's Subject file loaded for ``layout``, or None when none is set."""
    path = context.scene.romo.subject_file
    return load_subject(bpy.path.abspath(path), layout) if path else None


class CalibrateJob(JobOperator):
    def prepare(self, context):
        if not self.filepath:
            raise RomoError("choose where to save the subject file")
        self._take = take_collection(context)
        self._layout, self._markers = labelled_markers(self._take)
        self._path = bpy.path.abspath(self.filepath)
        if not self._path.lower().endswith(".json"):
            self._path += ".json"

    def job(self, context):
        name = os.path.splitext(os.path.basename(self._path))[0]
        return threaded(calibrate, self._markers, self._layout, name=name, source=self._take.name)

    def apply(self, context, result):
        save_subject(self._path, result)
        context.scene.romo.subject_file = self._path
        for line in result.warnings:
            self.report({"WARNING"}, line)
        if self._take.get("romo_rom_hint"):
            self.report({"WARNING"}, f"{self._take.name}: {self._take['romo_rom_hint']}")
        return (f"Calibrated '{result.name}' from {result.source['frames']} frames: marker residual "
                f"{result.residual_mm['mean']:.2f} mm; Subject set to {self._path}")


class ROMO_OT_calibrate_subject(CalibrateJob, bpy.types.Operator, ExportHelper):
    """Measure the performer from this take (a range-of-motion take: T-pose, then every joint
    through its range) into a subject file, and solve with it from now on"""

    bl_idname = "romo.calibrate_subject"
    bl_label = "Calibrate from this take"
    bl_options = {"REGISTER"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def invoke(self, context, event):
        if bpy.app.background or context.window is None or self.filepath:
            return self.execute(context)
        return ExportHelper.invoke(self, context, event)


CLASSES = (ROMO_OT_calibrate_subject,)
