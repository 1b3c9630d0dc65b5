"""C3D read and write.

The readers produce the same ``RawC3D`` (source units and axes, exactly as
stored): the project's own checked reader (c3d_numpy) first, then ezc3d and the
pure-Python ``c3d`` package in a child process (c3d_native) for structures it
does not understand. One conversion turns that into a ``Capture`` in metres,
Blender Z up.
"""

import os
import re
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from ..errors import RomoError
from .atomic_files import part_path
from .c3d_native import MODEL_OUTPUT_GROUPS, short_reason
from .c3d_numpy import clean_text, truncation_message
from .capture import Capture

UNIT_SCALE = {"mm": 0.001, "cm": 0.01, "dm": 0.1, "m": 1.0, "in": 0.0254}
# Spelled-out and cut-off units as writers store them ("mete" is "meters" in 4 chars).
_UNIT_PREFIXES = (("milli", "mm"), ("centi", "cm"), ("deci", "dm"), ("met", "m"), ("inch", "in"))
# Plug-in Gait segment axes (origin/anterior/lateral/proximal) and centre-of-mass points.
# Vicon model outputs stored as points: Plug-in Gait's segment axes (PELO...), its joint centres
# (LHJC ... RWJC) and the static pelvis points (LPelvis), the centre of mass
_BONE_POINT = re.compile(r"^(HED|TRX|PEL|[LR](CL|FE|FO|HN|HU|RA|TI|TO))[OALP]$|^CentreOfMass"
                         r"|^[LR][HKASEWFT]JC$|^[LR]Pelvis$")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


@dataclass
class RawC3D:
    points: np.ndarray  # float [frames, points, 3], source units and axes, NaN missing
    residuals: np.ndarray  # float [frames, points], NaN where missing
    labels: List[str]
    rate: float
    units: str = "mm"
    x_screen: Optional[str] = None
    y_screen: Optional[str] = None
    first_frame: int = 1
    groups: Dict[str, List[str]] = field(default_factory=dict)  # model-output groups
    frames_declared: Optional[int] = None  # what the header says
    frames_read: Optional[int] = None  # what the file holds (fewer only with allow_truncated)


# ---------------------------------------------------------------- axes


def _shown(text: str, width: int = 24) -> str:
    """A file's string for an error line: quoted, and cut where a damaged file runs on."""
    return repr(text if len(text) <= width else text[:width] + "...")


def _axis_vector(spec: str) -> np.ndarray:
    shown = _shown(spec)
    spec = spec.strip().upper()
    if len(spec) == 1:
        spec = "+" + spec
    if len(spec) != 2 or spec[0] not in "+-" or spec[1] not in _AXIS:
        raise RomoError(f"unknown axis {shown} in POINT:X_SCREEN/Y_SCREEN")
    v = np.zeros(3)
    v[_AXIS[spec[1]]] = 1.0 if spec[0] == "+" else -1.0
    return v


def axes_matrix(x_screen: str, y_screen: str) -> np.ndarray:
    """Rotation taking source coordinates to Blender's: screen X -> +X, screen up -> +Z."""
    bx, bz = _axis_vector(x_screen), _axis_vector(y_screen)
    if abs(bx @ bz) > 0.5:
        raise RomoError(f"X_SCREEN {_shown(x_screen)} and Y_SCREEN {_shown(y_screen)} name the same axis")
    by = np.cross(bz, bx)
    return np.stack([bx, by, bz])  # rows: Blender axes in source coordinates


# ---------------------------------------------------------------- readers


def _check_path(path: str):
    if not os.path.exists(path):
        raise RomoError("file not found", path)
    if os.path.isdir(path):
        raise RomoError("is a folder, not a C3D file", path)
    if not path.lower().endswith(".c3d"):
        raise RomoError("not a .c3d file", path)
    if os.path.getsize(path) == 0:
        raise RomoError("file is empty", path)
    if os.path.getsize(path) < 512:
        raise RomoError("file is truncated (shorter than one C3D block)", path)


def _read_numpy(path: str, allow_truncated: bool = False) -> RawC3D:
    from .c3d_numpy import read_points

    xyz, res, params, header = read_points(path, allow_truncated)
    P = params.get("POINT", {})
    labels = []
    for key in ["LABELS"] + [f"LABELS{i}" for i in range(2, 100)]:
        if key not in P or not isinstance(P[key], list):
            break
        labels += P[key]
    labels = labels[: xyz.shape[1]]

    def first(key):
        v = P.get(key)
        return str(v[0]) if isinstance(v, list) and v else None

    return RawC3D(xyz, res, labels, header["rate"], first("UNITS") or "mm",
                  first("X_SCREEN"), first("Y_SCREEN"), header["first_frame"],
                  {g: list(P[g]) for g in MODEL_OUTPUT_GROUPS if isinstance(P.get(g), list)},
                  header["frames_declared"], header["frames_read"])


def _read_fallback(path: str, allow_truncated: bool, own_reason: str) -> RawC3D:
    """ezc3d, then the ``c3d`` package, each in a child process (c3d_native); the
    header's frame count still has to agree with what they return."""
    from .c3d_native import READERS, ChildReadError, read_in_child
    from .c3d_numpy import declared_frames

    reasons = []
    for reader in READERS:
        try:
            raw = RawC3D(**read_in_child(path, reader))
        except ChildReadError as exc:
            reasons.append(f"{reader}: {exc}")
            continue
        declared = declared_frames(path)
        held = raw.points.shape[0]
        if declared and held < declared:
            if not allow_truncated:
                raise RomoError(truncation_message(declared, held), path)
        raw.frames_declared, raw.frames_read = declared or held, held
        return raw
    raise RomoError(f"cannot read C3D ({own_reason}; {'; '.join(reasons)})", path)


def read_raw(path, allow_truncated: bool = False) -> RawC3D:
    """Read a C3D as stored; one clear error (RomoError naming the file) if it cannot be.

    The project's reader (c3d_numpy) reads every file it can check; a file it finds
    damaged (truncated, pointers outside the file, impossible counts) is refused
    outright. Only a structure it does not understand goes to the native readers,
    which run in a child process so that a crash there cannot reach this one.
    ``allow_truncated`` reads the frames that are there (frames_declared /
    frames_read tell the difference).
    """
    from .c3d_numpy import C3DDamaged

    path = os.fspath(path)
    _check_path(path)
    try:
        with np.errstate(all="ignore"):  # a damaged file's garbage floats are data, not a warning line
            raw = _read_numpy(path, allow_truncated)
    except C3DDamaged as exc:
        raise RomoError(str(exc), path) from None
    except OSError as exc:
        raise RomoError(f"cannot read ({exc.strerror})", path) from None
    except Exception as exc:  # C3DFormatError, or a layout this reader has never met
        raw = _read_fallback(path, allow_truncated, short_reason(exc))
    if raw.points.shape[1] != len(raw.labels):
        # Some writers leave LABELS short; name the rest rather than refuse the file.
        raw.labels = (raw.labels + [f"*{i}" for i in range(len(raw.labels), raw.points.shape[1])])[: raw.points.shape[1]]
    return raw


# ---------------------------------------------------------------- Capture


def canonical_units(text: str) -> str:
    """POINT:UNITS as a key of UNIT_SCALE: padding stripped, spelled-out and cut-off
    names understood ("millimeters", "mete"), empty = mm; anything else is an error."""
    units = clean_text(text).lower() or "mm"
    if units in UNIT_SCALE:
        return units
    for prefix, unit in _UNIT_PREFIXES:
        if units.startswith(prefix) or (len(units) >= 3 and prefix.startswith(units)):
            return unit
    raise RomoError(f"unknown POINT:UNITS {_shown(text)} (expected one of {', '.join(UNIT_SCALE)})")


def _unique(labels: List[str]) -> List[str]:
    seen, out = {}, []
    for lab in labels:
        if lab in seen:
            seen[lab] += 1
            new = f"{lab}.{seen[lab]:03d}"
            while new in seen:
                seen[lab] += 1
                new = f"{lab}.{seen[lab]:03d}"
            out.append(new)
            seen[new] = 0
        else:
            seen[lab] = 0
            out.append(lab)
    return out


def _is_model_output(label: str, groups: Dict[str, List[str]]) -> bool:
    name = label.split(":")[-1]
    return _BONE_POINT.match(name) is not None or any(
        label in g or name in g for g in groups.values())


def _negate(spec: str) -> str:
    v = _axis_vector(spec)
    return ("-" if v.sum() > 0 else "+") + "XYZ"[int(np.abs(v).argmax())]


def _upside_down(points: np.ndarray, y_screen: str) -> bool:
    """True when nearly every sample lies below the floor along the declared up axis."""
    v = _axis_vector(y_screen)
    axis = int(np.abs(v).argmax())
    height = points[::10, :, axis] * v[axis]  # every 10th frame is plenty for a vote
    height = height[np.isfinite(height) & (height != 0)]
    return height.size > 0 and np.mean(height < 0) > 0.95


def raw_to_capture(raw: RawC3D, name: str = "", keep_model_outputs: bool = False,
                   up_axis: str = "auto") -> Capture:
    if raw.points.shape[1] == 0:
        raise RomoError("no marker points in this file (analog or force-plate data only)")
    units = canonical_units(raw.units)
    if not np.isfinite(raw.rate) or raw.rate <= 0:
        raise RomoError(f"POINT:RATE is {raw.rate}, not a positive frame rate")
    if up_axis == "auto":
        xs, ys = (raw.x_screen or "+X"), (raw.y_screen or "+Z")
    elif up_axis in ("Z", "Y"):
        xs, ys = "+X", "+" + up_axis
    else:
        raise RomoError(f"up_axis must be auto, Z or Y, got {up_axis!r}")
    if up_axis == "auto" and _upside_down(raw.points, ys):
        # Some writers (Qualisys) declare screen axes that show the lab upside
        # down; turning 180 degrees about the screen's depth axis keeps handedness.
        xs, ys = _negate(xs), _negate(ys)
    keep = [i for i, lab in enumerate(raw.labels)
            if keep_model_outputs or not _is_model_output(lab, raw.groups)]
    all_kept = len(keep) == raw.points.shape[1]
    pts = raw.points if all_kept else raw.points[:, keep]
    res = raw.residuals if all_kept else raw.residuals[:, keep]
    # Residual < 0 is the C3D mark for an invalid sample; NaN/inf are never data,
    # and older writers mark gaps as exactly (0, 0, 0) with a zero residual.
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    bad = ~(res >= 0) | ~np.isfinite(x + y + z) | ((x == 0) & (y == 0) & (z == 0))
    # The axes matrix is a signed permutation: copy columns instead of a matmul.
    rot = axes_matrix(xs, ys)
    out = np.empty(pts.shape, dtype=np.float32)
    for axis in range(3):
        src = int(np.abs(rot[axis]).argmax())
        np.multiply(pts[..., src], rot[axis, src] * UNIT_SCALE[units], out=out[..., axis], casting="unsafe")
    out[bad] = np.nan
    res = np.where(bad, np.nan, res * UNIT_SCALE[units]).astype(np.float32)
    subjects, labels = [], []
    for lab in (raw.labels[i] for i in keep):
        subj, sep, marker = lab.rpartition(":")
        subjects.append(subj if sep else "")
        labels.append(marker if sep else lab)
    # Uniqueness holds for the full name: two subjects may both carry LFHD.
    full = _unique([f"{s}:{l}" if s else l for s, l in zip(subjects, labels)])
    labels = [f.rpartition(":")[2] if s else f for f, s in zip(full, subjects)]
    return Capture(positions=out, labels=labels, frame_rate=raw.rate,
                   subjects=subjects, residuals=res,
                   first_frame=raw.first_frame, source_units=units, source_axes=(xs, ys),
                   name=name, frames_declared=raw.frames_declared)


def take_name(path) -> str:
    return os.path.splitext(os.path.basename(os.fspath(path)))[0]


UP_AXES = ("auto", "Z", "Y")


def add_up_axis_argument(p):
    """A command's ``--up-axis`` (read_c3d's ``up_axis``), for files that declare their axes wrong."""
    p.add_argument("--up-axis", choices=UP_AXES, default="auto",
                   help="the file's up axis: auto (its declared screen axes), or Z / Y where a file declares them "
                        "wrong (a Y-up lab's file declaring Z up; as the importer's Up Axis)")


def read_c3d(path, keep_model_outputs: bool = False, up_axis: str = "auto",
             allow_truncated: bool = False) -> Capture:
    """Read any C3D into a Capture (metres, Z up), or raise RomoError naming the file.

    A file holding fewer frames than its header declares is refused unless
    ``allow_truncated``; then ``Capture.frames_declared`` keeps the header's count."""
    raw = read_raw(path, allow_truncated)
    try:
        with np.errstate(all="ignore"):
            return raw_to_capture(raw, take_name(path), keep_model_outputs, up_axis)
    except RomoError as exc:
        raise RomoError(str(exc), path) from None


# ---------------------------------------------------------------- writer


def write_c3d(capture: Capture, path, units: Optional[str] = None) -> None:
    """Write labels, positions and residuals; gaps are marked invalid (residual -1).

    Coordinates go back to the capture's source units and axes, so a file that
    was read is written back the way it came.
    """
    import ezc3d

    path = os.fspath(path)
    units = (units or capture.source_units or "mm").lower()
    if units not in UNIT_SCALE:
        raise RomoError(f"unknown units {units!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise RomoError("output folder does not exist", path)
    if not os.access(folder, os.W_OK):
        raise RomoError("output folder is not writable", path)
    xs, ys = capture.source_axes
    pos = capture.positions.astype(np.float64) / UNIT_SCALE[units]
    pos = pos @ axes_matrix(xs, ys)  # inverse rotation (orthogonal)
    missing = np.isnan(pos[..., 0])
    res = (np.zeros(missing.shape) if capture.residuals is None
           else np.nan_to_num(capture.residuals.astype(np.float64) / UNIT_SCALE[units]))
    res[missing] = -1.0
    T, P = missing.shape
    data = np.ones((4, P, T))
    data[:3] = np.where(missing[..., None], 0.0, pos).transpose(2, 1, 0)

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [capture.frame_rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(capture.full_labels())
    c.add_parameter("POINT", "UNITS", [units])
    c.add_parameter("POINT", "X_SCREEN", [xs])
    c.add_parameter("POINT", "Y_SCREEN", [ys])
    c["data"]["points"] = data
    if P:
        c["data"]["meta_points"]["residuals"] = res.T[None]
        c["data"]["meta_points"]["camera_masks"] = np.zeros((7, P, T), dtype=bool)
    c["header"]["points"]["first_frame"] = max(capture.first_frame - 1, 0)
    tmp = part_path(path)
    try:
        # ezc3d fails silently on an unwritable path: probe it ourselves first.
        with open(tmp, "wb"):
            pass
        c.write(tmp)
        if os.path.getsize(tmp) == 0:
            raise OSError("nothing was written")
        os.replace(tmp, path)  # never leave a half-written file under the real name
    except OSError as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        reason = exc.strerror or short_reason(exc)
        raise RomoError(f"cannot write ({reason})", path) from None


def c3d_paths(items) -> list:
    """The .c3d files named, folders expanded (sorted), each once."""
    import glob
    items = [items] if isinstance(items, str) else list(items)
    out = []
    for item in items:
        if os.path.isdir(item):
            found = sorted(glob.glob(os.path.join(item, "*.c3d")) + glob.glob(os.path.join(item, "*.C3D")))
            if not found:
                raise RomoError("no .c3d files in this folder", item)
            out += found
        else:
            out.append(item)
    return list(dict.fromkeys(out))
