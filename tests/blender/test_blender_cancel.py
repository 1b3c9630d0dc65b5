"""Esc during a running Label or Solve: the operator's own modal handler stops the
worker and the scene is exactly as it was.

bpy in background mode has no window, so no event loop delivers timer and key events;
the test plays them: it runs the operator's prepare/job, feeds its ``modal`` a TIMER
event (the worker is then busy) and an ESC event, the way Blender's window manager does.
"""

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import addon_module, import_synthetic_take

pytestmark = pytest.mark.blender


def snapshot(take):
    """What a Label or Solve would change: data-blocks, the take's collections and its
    stored stage arrays (their versioned cache keys are custom properties)."""
    import bpy
    blocks = {kind: sorted(x.name for x in getattr(bpy.data, kind))
              for kind in ("objects", "collections", "actions", "armatures", "meshes", "materials")}
    props = {k: repr(take[k]) for k in take.keys()}
    return blocks, props, sorted(c.name for c in take.children)


def escape_while_running(job_class, context):
    import bpy

    class Probe(job_class):  # the operator's code, outside Blender's registry
        bl_label = "probe"
        per_frame = False
        reports = []

        def report(self, kind, text):
            self.reports.append((kind, text))

    op = Probe()
    op.prepare(context)
    op._gen = op.job(context)
    modal_context = SimpleNamespace(window_manager=context.window_manager, workspace=bpy.data.workspaces[0])
    before = threading.active_count()
    assert op.modal(modal_context, SimpleNamespace(type="TIMER")) == {"RUNNING_MODAL"}
    busy = threading.active_count()
    assert op.modal(modal_context, SimpleNamespace(type="ESC")) == {"CANCELLED"}
    assert threading.active_count() < busy  # the worker has stopped
    assert threading.active_count() <= before
    return op.reports


def test_escape_during_label_changes_nothing(label_models, scene, tmp_path):
    import bpy
    coll, _ = import_synthetic_take(tmp_path, "esc", 900, 21)
    scene.romo.layout = "production"
    before = snapshot(coll)
    reports = escape_while_running(addon_module("label").LabelJob, bpy.context)
    assert snapshot(coll) == before
    assert reports == [({"WARNING"}, "probe: cancelled, nothing changed")]
    assert bpy.ops.romo.label() == {"FINISHED"}  # and the take still labels normally
    assert "esc labelled" in bpy.data.collections


def test_escape_during_solve_changes_nothing(scene, tmp_path):
    import bpy
    from romo_blender.body.layouts import load_layout
    coll, truth = import_synthetic_take(tmp_path, "esc", 1500, 22)
    raw = addon_module("take_store").capture_for_collection(coll)
    truth[~raw.visible] = -1
    LabelState = addon_module("label_state").LabelState
    LabelState(coll, load_layout("production"), raw, truth, np.where(raw.visible, 0.9, np.nan)).rebuild(bpy.context)
    before = snapshot(coll)
    escape_while_running(addon_module("solve").SolveJob, bpy.context)
    assert snapshot(coll) == before
    assert not any(o.type == "ARMATURE" for o in bpy.data.objects)
    assert bpy.ops.romo.solve() == {"FINISHED"}
    assert any(o.type == "ARMATURE" for o in bpy.data.objects)
