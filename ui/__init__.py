"""Panels: they draw and call operators; they compute nothing."""

import bpy

from . import panel

CLASSES = panel.CLASSES


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
