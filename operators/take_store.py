"""Where a take's parsed arrays live between stages and sessions.

The collection carries the path of an .npz cache (next to the .blend when it
is saved, else in the temp folder) and the source file, so any stage can get
the Capture back without reading fcurves. The PC2 point caches the marker clouds
play live in the same folder and are referenced relatively (``//<blend>_romo_cache/...``),
so a take moves with its folder (point_caches.py writes a missing one again).
"""

import os
import re
import shutil
import tempfile
import uuid

import bpy

from ..romo_blender.errors import RomoError
from ..romo_blender.io.c3d_io import read_c3d
from ..romo_blender.io.point_cache import pack_columns, packed_positions, write_pc2
from ..romo_blender.io.take_cache import load_capture, save_capture
from .markers import POINT_CACHE, cache_modifier


def cache_dir(blend_path=None) -> str:
    blend_path = blend_path or bpy.data.filepath
    if blend_path:
        base, _ = os.path.splitext(blend_path)
        return base + "_romo_cache"
    return temp_cache_dir()


def temp_cache_dir() -> str:
    """Where caches of takes in an unsaved file live until its first save."""
    return os.path.join(tempfile.gettempdir(), "romo_cache")


TEMP_CACHE_DAYS = 7  # unsaved sessions' caches older than this are removed at start-up


def prune_temp_caches(max_age_days: float = TEMP_CACHE_DAYS, now=None) -> int:
    """Delete temp-folder caches of unsaved sessions older than ``max_age_days``; returns
    how many files went. Saved takes keep theirs beside the .blend and are never touched;
    a recovered auto-save whose cache is gone re-reads its source C3D."""
    import time
    folder = temp_cache_dir()
    now = time.time() if now is None else now
    removed = 0
    try:
        names = os.listdir(folder)
    except OSError:
        return 0
    for name in names:
        path = os.path.join(folder, name)
        try:
            if name.endswith((".npz", ".npy", ".pc2")) and now - os.path.getmtime(path) > max_age_days * 86400:
                os.remove(path)
                removed += 1
        except OSError:
            pass  # another Blender may be using or removing it
    return removed


ON_REGISTER = (prune_temp_caches,)


def _write_cache(capture, path):
    try:
        save_capture(capture, path)
    except OSError:
        pass  # the cache is an optimisation; the source file is the fallback


def new_cache_path(take_name: str, key: str, ext: str) -> str:
    """A new file in the cache folder: every write gets its own name (undo brings back old paths)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", take_name)
    return os.path.join(cache_dir(), f"{safe}{'_' + key if key else ''}_{uuid.uuid4().hex[:12]}{ext}")


def blender_path(path: str) -> str:
    """``path`` as the .blend holds it: relative (``//...``) once the file is saved, absolute
    before (Blender's first save makes every path relative to where the file goes)."""
    if not bpy.data.filepath:
        return path
    try:
        return bpy.path.relpath(path)
    except ValueError:  # another drive (Windows): only an absolute path reaches it
        return path


def write_point_cache(path, capture, scale):
    """The take's positions (scene units) as a PC2 file, columns packed onto shared cache
    points; returns each column's cache point."""
    slots, n = pack_columns(capture.visible)
    write_pc2(path, packed_positions(capture.positions * scale, slots, n))
    return slots


def store_point_cache(take, capture, scale, key="points"):
    """(path for the Mesh Cache modifier, cache point of each column) of a new PC2 file in
    the cache folder, written before the scene needs it (36,000 x 80: 35 MB, 0.5 s)."""
    path = new_cache_path(take.name, key, ".pc2")
    return blender_path(path), write_point_cache(path, capture, scale)


def remove_point_cache(cloud):
    """Delete the file a point cloud plays when it is one of RoMo's caches (derived data: an
    undo or a reopened file that needs it again gets it written again, see point_caches)."""
    mod = cache_modifier(cloud)
    path = bpy.path.abspath(mod.filepath) if mod is not None else ""
    if path and os.path.dirname(os.path.abspath(path)) in (cache_dir(), temp_cache_dir()):
        try:
            os.remove(path)
        except OSError:
            pass


def store_capture(collection, capture, source_path, up_axis):
    """Cache the parsed take. Written before the import returns, not in a thread: Blender does
    not support Python threads that outlive an operator (background Blender crashed in the undo
    step pushed right after an import while a thread still wrote the .npz; the write takes 0.2-0.3 s
    for a 10-minute take, uncompressed)."""
    path = new_cache_path(collection.name, "", ".npz")
    _write_cache(capture, path)
    collection["romo_cache"] = path
    collection["romo_source"] = os.path.abspath(source_path)
    collection["romo_up_axis"] = up_axis
    if capture.truncated:  # re-reading the source must accept the same cut-off file
        collection["romo_frames_declared"] = capture.frames_declared


def store_array(take, key: str, array):
    """Stage results (labels, confidences...) saved beside the take, path on the take.

    Every store writes a new file: the take's property is undo-able, so undo
    brings back the path of the previous version, which is still on disk.
    """
    import numpy as np
    path = new_cache_path(take.name, key, ".npz")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez_compressed(path, data=array)
    take[f"romo_{key}"] = path
    return path


def load_array(take, key: str):
    import numpy as np
    path = take.get(f"romo_{key}", "")
    if not path or not os.path.isfile(path):
        raise RomoError(f"take '{take.name}' has no saved {key} (run that step again)")
    with np.load(path) as data:
        return data["data"]


def capture_for_collection(collection):
    """The take's Capture: cached arrays, else the source C3D read again."""
    if "romo_source" not in collection:
        raise RomoError(f"collection '{collection.name}' is not a RoMo take (import a C3D first)")
    cache = collection.get("romo_cache", "")
    if cache and os.path.isfile(cache):
        return load_capture(cache)
    return read_c3d(collection["romo_source"], up_axis=collection.get("romo_up_axis", "auto"),
                    allow_truncated="romo_frames_declared" in collection)


def take_frames(take, n_frames):
    """Scene frame of each capture row, as the import placed them."""
    import numpy as np
    start = take.get("romo_first_frame", 1.0)
    step = take.get("romo_frame_step", 1.0)
    return start + np.arange(n_frames, dtype=np.float32) * step


def stage_collection(take, role: str, create: bool = True):
    """The take's child collection for one stage (raw, labelled, unlabelled, solved)."""
    for child in take.children:
        if child.get("romo_role") == role:
            return child
    if not create:
        return None
    child = bpy.data.collections.new(f"{take.name} {role}")
    child["romo_role"] = role
    take.children.link(child)
    return child


def take_of(collection):
    """The take a collection belongs to (itself, or the take holding this stage)."""
    if "romo_source" in collection:
        return collection
    return next((c for c in bpy.data.collections if "romo_source" in c and collection.name in c.children), None)


def take_collection(context):
    """The take the user means: the active collection, or the active object's."""
    coll = take_of(context.collection) if context.collection else None
    obj = context.active_object
    if coll is None and obj is not None:
        coll = next((t for t in map(take_of, obj.users_collection) if t is not None), None)
    if coll is None:
        coll = next((c for c in bpy.data.collections if "romo_source" in c), None)
    if coll is None:
        raise RomoError("no imported take in this file (use Import C3D first)")
    return coll


def _copy_into(src, folder):
    """``src`` copied into ``folder`` (kept where it is if that fails: the old path still works)."""
    if not src or not os.path.isfile(src) or os.path.dirname(os.path.abspath(src)) == folder:
        return src
    try:
        os.makedirs(folder, exist_ok=True)
        dst = os.path.join(folder, os.path.basename(src))
        shutil.copyfile(src, dst)
        return dst
    except OSError:
        return src


def point_clouds():
    """(object, Mesh Cache modifier) of every take's point cloud in the file."""
    for obj in bpy.data.objects:
        mod = cache_modifier(obj) if obj.get(POINT_CACHE) else None
        if mod is not None:
            yield obj, mod


@bpy.app.handlers.persistent
def move_caches_beside_blend(*args):
    """Before a save, caches move next to the .blend, so the saved paths point there."""
    blend_path = next((a for a in args if isinstance(a, str) and a), bpy.data.filepath)
    if not blend_path:
        return
    target = cache_dir(blend_path)
    for coll in bpy.data.collections:
        # Every cached array the take points at (the capture .npz, stage results .npy).
        for key in [k for k in coll.keys() if isinstance(coll[k], str) and coll[k].endswith((".npz", ".npy"))]:
            coll[key] = _copy_into(coll[key], target)  # the source C3D stays the fallback
    for _, mod in point_clouds():
        # Relative to the file as it is now: the save rebases relative paths to where it goes.
        mod.filepath = blender_path(_copy_into(bpy.path.abspath(mod.filepath), target))


def temp_files_in_use() -> set:
    """The temp-folder caches this file points at (an unsaved session's)."""
    folder = temp_cache_dir()
    paths = [c[k] for c in bpy.data.collections for k in c.keys() if isinstance(c[k], str)]
    paths += [bpy.path.abspath(mod.filepath) for _, mod in point_clouds()]
    return {p for p in paths if os.path.dirname(os.path.abspath(p)) == folder and os.path.isfile(p)}


HANDLERS = ((bpy.app.handlers.save_pre, move_caches_beside_blend),)
