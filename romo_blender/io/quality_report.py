"""A per-take quality report: numbers (JSON) and a timeline picture (PNG).

The timeline has one row per layout marker and time running left to right:
measured samples green, gap-filled blue, low-confidence orange, missing dark
red, outside the marker's first..last sighting grey. The PNG is written with
zlib only, so Blender (which has no matplotlib) can make and show it too.
"""

import struct
import zlib
from typing import List, Optional

import numpy as np

from ..constants import REFERENCE_RATE, UNSURE
from .atomic_files import atomic_open

COLOURS = {
    "measured": (60, 170, 75),
    "filled": (60, 110, 220),
    "unsure": (240, 150, 30),
    "missing": (150, 25, 25),
    "outside": (70, 70, 70),
}
ROW_PX = 6
MAX_WIDTH = 1600


def write_png(path, rgb: np.ndarray) -> None:
    """An 8-bit RGB PNG from a [H, W, 3] uint8 array."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    with atomic_open(path, "wb") as fh:
        fh.write(png)


def sample_states(present, filled=None, confidence=None, low: float = UNSURE) -> np.ndarray:
    """int [frames, markers] index into COLOURS' order."""
    present = np.asarray(present, dtype=bool)
    T, M = present.shape
    keys = list(COLOURS)
    state = np.full((T, M), keys.index("missing"), dtype=np.int8)
    seen = present.any(axis=0)
    first = np.where(seen, present.argmax(axis=0), T)
    last = np.where(seen, T - 1 - present[::-1].argmax(axis=0), -1)
    t = np.arange(T)[:, None]
    state[(t < first) | (t > last)] = keys.index("outside")
    state[present] = keys.index("measured")
    if confidence is not None:
        unsure = present & (np.nan_to_num(confidence, nan=1.0) < low)
        state[unsure] = keys.index("unsure")
    if filled is not None:
        state[np.asarray(filled, dtype=bool)] = keys.index("filled")
    return state


def timeline_image(state: np.ndarray) -> np.ndarray:
    """[markers * ROW_PX, <= MAX_WIDTH, 3]: the worst state of each column's frames wins."""
    T, M = state.shape
    width = max(1, min(T, MAX_WIDTH))
    bins = np.linspace(0, T, width + 1).astype(int)
    # Severity order for pooling frames into one pixel: missing > unsure > filled > measured > outside.
    severity = np.array([1, 2, 3, 4, 0])  # indexed by COLOURS order
    rank = severity[state]
    pooled = np.maximum.reduceat(rank, bins[:-1], axis=0) if T else np.zeros((1, M), int)
    inverse = np.argsort(severity)
    states = inverse[pooled]  # [width, M]
    palette = np.array(list(COLOURS.values()), dtype=np.uint8)
    img = palette[states.T]  # [M, width, 3]
    img = np.repeat(img, ROW_PX, axis=0)
    img[ROW_PX - 1::ROW_PX] = (img[ROW_PX - 1::ROW_PX] * 0.6).astype(np.uint8)  # row separators
    return img


def take_report(names: List[str], present, filled=None, confidence=None, low: float = UNSURE,
                frame_rate: float = REFERENCE_RATE) -> dict:
    """Per-marker numbers: present / filled / low-confidence percent and longest gap (frames)."""
    state = sample_states(present, filled, confidence, low)
    keys = list(COLOURS)
    rows = {}
    T = state.shape[0]
    for m, name in enumerate(names):
        col = state[:, m]
        missing = col == keys.index("missing")
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))))[::2]
        rows[name] = {
            "measured_percent": round(100.0 * float((col == keys.index("measured")).mean()), 2) if T else 0.0,
            "filled_percent": round(100.0 * float((col == keys.index("filled")).mean()), 2) if T else 0.0,
            "unsure_percent": round(100.0 * float((col == keys.index("unsure")).mean()), 2) if T else 0.0,
            "missing_percent": round(100.0 * float(missing.mean()), 2) if T else 0.0,
            "longest_gap_frames": int(runs.max()) if len(runs) else 0,
        }
    worst = sorted(rows, key=lambda n: -rows[n]["missing_percent"] - rows[n]["unsure_percent"])[:5]
    return {"frames": T, "frame_rate": frame_rate, "markers": rows, "worst_markers": worst,
            "legend": {k: "rgb(%d,%d,%d)" % v for k, v in COLOURS.items()}}


def write_report_png(path, present, filled=None, confidence=None, low: float = UNSURE) -> Optional[str]:
    write_png(path, timeline_image(sample_states(present, filled, confidence, low)))
    return str(path)
