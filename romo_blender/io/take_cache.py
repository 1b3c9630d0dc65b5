"""A capture saved as .npz, so later stages (label, solve) and later Blender
sessions read the parsed arrays back instead of walking fcurves frame by frame."""

import json
import os

import numpy as np

from ..errors import RomoError
from .capture import Capture

_ARRAYS = ("positions", "residuals", "filled")
_FIELDS = ("labels", "subjects", "frame_rate", "first_frame", "source_units", "source_axes", "name")


def save_capture(capture: Capture, path) -> str:
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    meta = {k: getattr(capture, k) for k in _FIELDS}
    arrays = {k: getattr(capture, k) for k in _ARRAYS if getattr(capture, k) is not None}
    tmp = path + ".part.npz"
    np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, path)
    return path


def load_capture(path) -> Capture:
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise RomoError("cached take not found", path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in _ARRAYS if k in data.files}
    except (OSError, ValueError, KeyError) as exc:
        raise RomoError(f"cached take is unreadable ({exc})", path) from None
    meta["source_axes"] = tuple(meta["source_axes"])
    return Capture(**arrays, **meta)
