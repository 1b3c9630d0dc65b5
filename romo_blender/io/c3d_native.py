"""The other readers (ezc3d, the pure-Python ``c3d`` package), run in a child process.

ezc3d is native code: on some damaged files it dies with SIGSEGV or never returns,
which no except clause can catch and which would take Blender (and the artist's
unsaved scene) with it. So ``read_in_child`` runs a reader in a fresh Python
process with a time limit and takes back plain arrays; a crash or a hang there is
one error line here. Only files the project's own reader could not parse come
this way (``c3d_io.read_raw``).

This file is also the child's script: it imports nothing of the project, so it
runs by path in Blender's bundled Python as in any other.
"""

import os
import subprocess
import sys
import tempfile
import warnings

import numpy as np

MODEL_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "REACTIONS", "SCALARS")
READERS = ("ezc3d", "pyc3d")
# A fallback read of a long take in pure Python takes seconds; past this it is stuck.
CHILD_TIMEOUT_S = float(os.environ.get("ROMO_READER_TIMEOUT", "60"))


def _text(v) -> str:
    return str(v).replace("\x00", " ").strip()


def _param(group: dict, name: str, default=None):
    entry = group.get(name)
    if entry is None:
        return default
    value = entry.get("value")
    if value is None or len(value) == 0:
        return default
    return value


def read_ezc3d(path: str) -> dict:
    import ezc3d

    c = ezc3d.c3d(path, extract_forceplat_data=False)
    P = c["parameters"].get("POINT", {})
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # [4, points, frames]
    res = c["data"]["meta_points"]["residuals"] if pts.shape[1] else np.zeros((1, 0, pts.shape[2]))
    res = np.asarray(res, dtype=np.float64)[0].T
    xs, ys = _param(P, "X_SCREEN"), _param(P, "Y_SCREEN")
    return {
        "points": pts[:3].transpose(2, 1, 0), "residuals": res,
        "labels": [_text(s) for s in (_param(P, "LABELS", []) or [])],
        "rate": float(c["header"]["points"]["frame_rate"] or (_param(P, "RATE", [0])[0])),
        "units": _text((_param(P, "UNITS", ["mm"]))[0]),
        "x_screen": None if xs is None else _text(xs[0]),
        "y_screen": None if ys is None else _text(ys[0]),
        "first_frame": int(c["header"]["points"]["first_frame"]) + 1,
        "groups": {g: [_text(s) for s in _param(P, g, [])] for g in MODEL_OUTPUT_GROUPS},
    }


def read_pyc3d(path: str) -> dict:
    import c3d

    def text(reader, key):
        p = reader.get(key)
        if p is None:
            return None
        try:
            vals = p.string_array if p.dimensions and len(p.dimensions) > 1 else [p.string_value]
        except Exception:
            return None
        return [_text(v) for v in np.asarray(vals).ravel()]

    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(fh)
        frames = [p[:, :4].copy() for _, p, _ in reader.read_frames(copy=True)]
        labels = [_text(s) for s in reader.point_labels]
        xs, ys = text(reader, "POINT:X_SCREEN"), text(reader, "POINT:Y_SCREEN")
        out = {"labels": labels, "units": (text(reader, "POINT:UNITS") or ["mm"])[0] or "mm",
               "x_screen": None if not xs else xs[0], "y_screen": None if not ys else ys[0],
               "groups": {g: text(reader, f"POINT:{g}") or [] for g in MODEL_OUTPUT_GROUPS},
               "rate": float(reader.point_rate), "first_frame": int(reader.first_frame)}
    data = np.stack(frames) if frames else np.zeros((0, len(labels), 4))
    out.update(points=data[..., :3], residuals=data[..., 3].copy())
    return out


def short_reason(exc, width: int = 120) -> str:
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    msg = msg.replace(": iostream error", "")
    if msg.startswith("The format is not standard"):
        msg = "non-standard parameter section"
    msg = msg.rstrip(". ")
    return msg if len(msg) <= width else msg[:width] + "..."


class ChildReadError(Exception):
    """The reader refused the file, crashed or timed out; the message says which."""


def read_in_child(path: str, reader: str, timeout: float = None) -> dict:
    """One reader's result for ``path``, read in a child process that cannot take this one down."""
    timeout = CHILD_TIMEOUT_S if timeout is None else timeout
    fd, out = tempfile.mkstemp(suffix=".npz", prefix="romo_read_")
    os.close(fd)
    env = dict(os.environ)
    # The child sees what this process sees (Blender's extension wheels included).
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
    try:
        try:
            proc = subprocess.run([sys.executable, os.path.abspath(__file__),
                                   reader, path, out], env=env, capture_output=True, text=True,
                                  timeout=timeout, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise ChildReadError(f"{reader} gave no answer in {timeout:g} s") from None
        except OSError as exc:
            raise ChildReadError(f"cannot start a reader process ({exc.strerror})") from None
        if proc.returncode < 0:
            raise ChildReadError(f"{reader} crashed on this file (signal {-proc.returncode})")
        if proc.returncode != 0:
            lines = [l for l in proc.stderr.strip().splitlines() if l.strip()]
            raise ChildReadError(short_reason(lines[-1]) if lines else f"{reader} failed (exit {proc.returncode})")
        with np.load(out, allow_pickle=False) as z:
            meta = {k: z[k] for k in z.files}
        groups = {g: [str(s) for s in meta[f"group_{g}"]] for g in MODEL_OUTPUT_GROUPS}
        return {"points": meta["points"], "residuals": meta["residuals"],
                "labels": [str(s) for s in meta["labels"]], "rate": float(meta["rate"]),
                "units": str(meta["units"]), "first_frame": int(meta["first_frame"]),
                "x_screen": str(meta["x_screen"]) or None, "y_screen": str(meta["y_screen"]) or None,
                "groups": groups}
    finally:
        if os.path.exists(out):
            os.remove(out)


def _child_main(argv) -> int:
    reader, path, out = argv
    try:
        r = (read_ezc3d if reader == "ezc3d" else read_pyc3d)(path)
    except Exception as exc:  # the parent shows this line as the reason
        print(short_reason(exc), file=sys.stderr)
        return 3
    arrays = {"points": np.asarray(r["points"], np.float64), "residuals": np.asarray(r["residuals"], np.float64),
              "labels": np.asarray(r["labels"], dtype=str), "rate": r["rate"], "units": r["units"],
              "first_frame": r["first_frame"], "x_screen": r["x_screen"] or "", "y_screen": r["y_screen"] or ""}
    for g in MODEL_OUTPUT_GROUPS:
        arrays[f"group_{g}"] = np.asarray(r["groups"].get(g, []), dtype=str)
    np.savez(out, **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
