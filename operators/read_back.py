"""Marker animation read back from Blender into a Capture, in bulk.

After the artist edits markers in the viewport, Blender holds the truth: this
reads every object's location and visibility keys with foreach_get (never
frame by frame) and resamples them on the take's frames. Keys are interpolated
linearly, as the importer writes them.
"""

import numpy as np

from ..romo_blender.io.capture import Capture


def _keys(fcurve):
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return None
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co[0::2], co[1::2]


def object_fcurves(obj):
    ad = obj.animation_data
    action = ad.action if ad else None
    if action is None:
        return {}
    if hasattr(action, "layers") and len(action.layers) and getattr(ad, "action_slot", None) is not None:
        strip = action.layers[0].strips[0]
        curves = strip.channelbag(ad.action_slot).fcurves
    else:
        curves = action.fcurves
    return {(fc.data_path, fc.array_index): fc for fc in curves}


def sample_object(obj, frames: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """[T, 3] positions of one marker object on ``frames``; NaN where hidden or unkeyed."""
    curves = object_fcurves(obj)
    out = np.full((len(frames), 3), np.nan, dtype=np.float32)
    xs = [_keys(curves.get(("location", i))) for i in range(3)]
    if any(k is None for k in xs):
        return out
    for i, (kf, kv) in enumerate(xs):
        out[:, i] = np.interp(frames, kf, kv) / scale
    first, last = min(k[0][0] for k in xs), max(k[0][-1] for k in xs)
    hidden = (frames < first) | (frames > last)
    hide = _keys(curves.get(("hide_viewport", 0)))
    if hide is not None:
        # Stepped channel: the last key at or before each frame decides.
        idx = np.searchsorted(hide[0], frames, side="right") - 1
        hidden |= (idx >= 0) & (hide[1][np.clip(idx, 0, None)] > 0.5)
    out[hidden] = np.nan
    return out


def capture_from_objects(objects, frames: np.ndarray, frame_rate: float, scale: float = 1.0,
                         name: str = "", template: Capture = None) -> Capture:
    """A Capture with one column per object, labelled by the object's ``romo_label`` (or name)."""
    frames = np.asarray(frames, dtype=np.float32)
    pos = np.stack([sample_object(o, frames, scale) for o in objects], axis=1) if objects else \
        np.zeros((len(frames), 0, 3), np.float32)
    labels = [o.get("romo_label", o.name) for o in objects]
    subjects = [o.get("romo_subject", "") for o in objects]
    kwargs = {}
    if template is not None:
        kwargs = dict(first_frame=template.first_frame, source_units=template.source_units,
                      source_axes=template.source_axes)
    return Capture(pos, labels, frame_rate, subjects=subjects, name=name, **kwargs)
