"""RoMo for Blender: label raw optical motion capture and solve it to a skeleton.

The extension root. ``romo_blender/`` is the Blender-free core; ``operators/``
and ``ui/`` are the thin Blender layers that call it.
"""

from . import operators, ui


def register():
    operators.register()
    ui.register()


def unregister():
    ui.unregister()
    operators.unregister()
