"""Thin Blender operators: Blender context in, core calls, Blender data out."""

import bpy

from . import import_c3d

MODULES = (import_c3d,)


def register():
    for mod in MODULES:
        for cls in mod.CLASSES:
            bpy.utils.register_class(cls)
        for menu, fn in getattr(mod, "MENUS", ()):
            menu.append(fn)


def unregister():
    for mod in reversed(MODULES):
        for menu, fn in getattr(mod, "MENUS", ()):
            menu.remove(fn)
        for cls in reversed(mod.CLASSES):
            bpy.utils.unregister_class(cls)
