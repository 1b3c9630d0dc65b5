"""Drive the extension inside the PyPI ``bpy`` module (tests, bench, headless jobs).

Not part of the add-on's run time: the add-on never imports this. bpy is
imported lazily, after BLENDER_USER_RESOURCES points at a private folder so a
run never touches the user's own Blender preferences.
"""

import os
import sys

from ..constants import REPO_ROOT
from .scratch import scratch_dir

EXTENSION_ID = "romo"


def import_bpy(user_resources=None):
    """Import bpy with a private user-resources folder (only effective before the first import)."""
    if "bpy" not in sys.modules:
        os.environ.setdefault("BLENDER_USER_RESOURCES",
                              user_resources or scratch_dir("romo_blender_user_"))
    try:
        import bpy
    except ImportError:
        from ..errors import RomoError
        raise RomoError("the bpy module is not installed (pip install bpy==4.2.0 numpy==1.26.4)") from None
    return bpy


def install_zip(zip_path) -> str:
    """Install and enable a built extension zip; returns the add-on module name."""
    bpy = import_bpy()
    result = bpy.ops.extensions.package_install_files(
        filepath=os.fspath(zip_path), repo="user_default", enable_on_install=True)
    if result != {"FINISHED"}:
        raise RuntimeError(f"installing {zip_path} failed: {result}")
    return f"bl_ext.user_default.{EXTENSION_ID}"


def enable_source_tree(source_dir=REPO_ROOT) -> str:
    """Enable the extension straight from a source checkout (a dev repository)."""
    bpy = import_bpy()
    import addon_utils

    repo_dir = scratch_dir("romo_dev_repo_")
    os.symlink(os.path.abspath(source_dir), os.path.join(repo_dir, EXTENSION_ID))
    prefs = bpy.context.preferences.extensions
    prefs.repos.new(name="romo_dev", module="romo_dev", custom_directory=repo_dir, source="USER")
    module = f"bl_ext.romo_dev.{EXTENSION_ID}"
    addon_utils.enable(module, default_set=True, handle_error=_raise)
    return module


def _raise(exc):
    raise exc


def empty_scene():
    import_bpy().ops.wm.read_homefile(use_empty=True)


def addon_module(name: str):
    """A module of the enabled extension (e.g. "operators.solve"), enabling the source
    tree first when no RoMo extension is enabled in this bpy session."""
    import importlib

    bpy = import_bpy()
    if not hasattr(bpy.types, "ROMO_OT_import_c3d"):
        enable_source_tree()
    package = next(m for m in sys.modules if m.startswith("bl_ext.") and m.endswith("." + EXTENSION_ID))
    return importlib.import_module(f"{package}.{name}")
