"""Marker layouts: which markers a capture has and where each one sits on the template.

A layout is a TOML file (format in ``README.md`` next to this file). ``load_layout`` takes
a bundled name (``production``, ``cmu41``) or a path to a user's own ``.toml`` and returns
a validated :class:`Layout`; every problem is a RomoError naming the file and the marker.
"""

import hashlib
import json
import os
import tomllib
from dataclasses import dataclass, field, replace
from typing import List

import numpy as np

from ...constants import LAYOUT_DIR
from ...errors import RomoError
from ..skeleton import JOINT_INDEX, JOINT_NAMES

PARTS = ("body", "left_hand", "right_hand")
_TOP_KEYS = {"name", "description", "reference_height", "marker_radius", "marker", "placement", "aliases",
             "wrist_bars"}
# [placement] ranges and their bounds (body.subject.lab_placement says what each moves)
_PLACEMENT_RANGES = {"segment_span": (0.0, 1.0), "segment_around": (-180.0, 180.0),
                     "joint_around": (-180.0, 180.0), "start_around": (-180.0, 180.0),
                     "hand_around": (-180.0, 180.0), "wrist_around": (-180.0, 180.0),
                     "wrist_shift": (-0.5, 0.5), "wrist_width": (0.3, 2.0), "torso_shift": (-0.15, 0.15),
                     "foot_shift": (-0.1, 0.1), "pelvis_width": (0.5, 2.0), "pelvis_back_width": (0.5, 2.5),
                     "head_width": (0.5, 2.0)}
_PLACEMENT_KEYS = {"probability", "mirrored", "mirror_probability", "joint_markers", *_PLACEMENT_RANGES}
_MARKER_KEYS = {"name", "joint", "offset", "part", "stick", "radius"}


@dataclass
class Layout:
    name: str
    names: List[str]  # marker names, in layout (label) order
    joints: np.ndarray  # int [M], joint index each marker rides
    offsets: np.ndarray  # float [M, 3], metres in the joint's rest frame (1.75 m template)
    parts: List[str]  # per marker, one of PARTS
    sticks: np.ndarray  # float [M], stick length (0 = on the skin)
    radii: np.ndarray  # float [M], marker radius
    reference_height: float = 1.75
    path: str = ""
    # how other labs place this marker set (the generator's subjects vary with it):
    # {"probability": p, "segment_span": [lo, hi], "pelvis_width": [lo, hi]}, empty = fixed
    placement: dict = field(default_factory=dict)
    # other names files use for these markers: {"L_Knee": "LKNE", ...} ([aliases] table)
    aliases: dict = field(default_factory=dict)
    description: str = ""  # where the set comes from (the menu's tooltip)
    # (thumb side, little-finger side, elbow, upper arm) marker names of each wrist bar: the
    # take check tells a bar's two ends apart by which lies inside the elbow's bend
    wrist_bars: List[tuple] = field(default_factory=list)
    part_index: np.ndarray = field(init=False)  # int [M]: index into PARTS

    def __post_init__(self):
        self.part_index = np.array([PARTS.index(p) for p in self.parts], dtype=np.int64)

    @property
    def n_markers(self) -> int:
        return len(self.names)

    def part_markers(self, part: str) -> np.ndarray:
        return np.flatnonzero(self.part_index == PARTS.index(part))

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise RomoError(f"layout {self.name!r} has no marker {name!r}") from None

    def digest(self) -> str:
        """sha256 of what generated subjects are drawn from (markers, placement table): the key
        of anything derived from them, so an edited layout of the same name derives its own."""
        h = hashlib.sha256()
        for a in (self.joints, self.offsets, self.sticks, self.radii):
            h.update(np.ascontiguousarray(a, np.float64).tobytes())
        h.update(json.dumps([self.name, self.names, self.parts, float(self.reference_height), self.placement],
                            sort_keys=True, default=str).encode())
        return h.hexdigest()


def available_layouts() -> List[str]:
    return sorted(f[:-5] for f in os.listdir(LAYOUT_DIR) if f.endswith(".toml"))


def _resolve(name_or_path) -> str:
    s = os.fspath(name_or_path)
    if os.sep in s or s.endswith(".toml") or (os.altsep and os.altsep in s):
        if not os.path.isfile(s):
            raise RomoError("layout file not found", s)
        return s
    path = os.path.join(LAYOUT_DIR, s + ".toml")
    if not os.path.isfile(path):
        raise RomoError(f"unknown layout {s!r} (bundled: {', '.join(available_layouts())}; "
                        "or give a path to a .toml file)")
    return path


def _number(value, what, path, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise RomoError(f"{what} must be a number, got {value!r}", path)
    if positive and value < 0:
        raise RomoError(f"{what} must not be negative, got {value}", path)
    return float(value)


def parse_layout(data: dict, path: str = "<layout>") -> Layout:
    """Validate a parsed TOML table and build a Layout."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise RomoError(f"unknown key(s) {sorted(unknown)} (expected {sorted(_TOP_KEYS)})", path)
    name = data.get("name") or os.path.splitext(os.path.basename(path))[0]
    if not isinstance(name, str):
        raise RomoError("name must be a string", path)
    ref_h = _number(data.get("reference_height", 1.75), "reference_height", path, True)
    radius = _number(data.get("marker_radius", 0.0095), "marker_radius", path, True)
    markers = data.get("marker")
    if not isinstance(markers, list) or not markers:
        raise RomoError("no markers: add [[marker]] tables with name, joint, offset, part", path)
    names, joints, offsets, parts, sticks, radii = [], [], [], [], [], []
    for i, m in enumerate(markers):
        where = f"marker {i + 1}" + (f" ({m.get('name')})" if isinstance(m, dict) and m.get("name") else "")
        if not isinstance(m, dict):
            raise RomoError(f"{where}: must be a [[marker]] table", path)
        bad = set(m) - _MARKER_KEYS
        if bad:
            raise RomoError(f"{where}: unknown key(s) {sorted(bad)} (expected {sorted(_MARKER_KEYS)})", path)
        for key in ("name", "joint", "offset", "part"):
            if key not in m:
                raise RomoError(f"{where}: missing '{key}'", path)
        nm = m["name"]
        if not isinstance(nm, str) or not nm.strip() or nm.startswith("*") or ":" in nm:
            raise RomoError(f"{where}: name must be a non-empty string without '*' or ':'", path)
        if nm in names:
            raise RomoError(f"{where}: duplicate marker name {nm!r}", path)
        if m["joint"] not in JOINT_INDEX:
            raise RomoError(f"{where}: unknown joint {m['joint']!r} (one of: {', '.join(JOINT_NAMES)})", path)
        off = m["offset"]
        if not isinstance(off, list) or len(off) != 3:
            raise RomoError(f"{where}: offset must be [x, y, z] in metres", path)
        off = [_number(v, f"{where}: offset", path) for v in off]
        if np.linalg.norm(off) > 0.5:
            raise RomoError(f"{where}: offset {off} is more than 0.5 m from its joint (metres, not mm?)", path)
        if m["part"] not in PARTS:
            raise RomoError(f"{where}: part must be one of {', '.join(PARTS)}, got {m['part']!r}", path)
        names.append(nm)
        joints.append(JOINT_INDEX[m["joint"]])
        offsets.append(off)
        parts.append(m["part"])
        sticks.append(_number(m.get("stick", 0.0), f"{where}: stick", path, True))
        radii.append(_number(m.get("radius", radius), f"{where}: radius", path, True))
    return Layout(name=name, names=names, joints=np.array(joints, dtype=np.int64),
                  offsets=np.array(offsets, dtype=np.float64), parts=parts,
                  sticks=np.array(sticks), radii=np.array(radii), reference_height=ref_h, path=path,
                  placement=_placement(data.get("placement", {}), path, names),
                  aliases=parse_aliases(data.get("aliases", {}), names, name, path),
                  description=str(data.get("description", "")),
                  wrist_bars=_wrist_bars(data.get("wrist_bars", []), names, path))


def _wrist_bars(value, names, path) -> list:
    """The optional wrist_bars list: [thumb side, little-finger side, elbow, upper arm] names."""
    what = "wrist_bars must be a list of [thumb, little_finger, elbow, upper_arm] marker names"
    if not isinstance(value, list):
        raise RomoError(what, path)
    bars = []
    for bar in value:
        if not isinstance(bar, list) or len(bar) != 4 or not all(isinstance(n, str) for n in bar) \
                or len(set(bar)) != 4:
            raise RomoError(f"{what}, four different ones each; got {bar!r}", path)
        unknown = [n for n in bar if n not in names]
        if unknown:
            raise RomoError(f"wrist_bars: unknown marker(s) {unknown}", path)
        bars.append(tuple(bar))
    return bars


def parse_aliases(table, names, layout_name, path) -> dict:
    """An [aliases] table {file name: layout marker name}, checked: every target is a marker of
    the layout and no alias is itself one of its markers (it would hide that marker)."""
    if not isinstance(table, dict):
        raise RomoError("aliases must be a table of name = \"MARKER\" lines", path)
    bad = [f"{k} = {v!r}" for k, v in table.items() if not isinstance(v, str) or v not in names]
    if bad:
        raise RomoError(f"aliases name no marker of layout {layout_name!r}: {', '.join(bad[:5])}", path)
    hiding = [k for k in table if k in names and table[k] != k]
    if hiding:
        raise RomoError(f"aliases rename markers of the layout itself: {', '.join(hiding[:5])}", path)
    return dict(table)


def _probability(table, key, path, default=0.5) -> float:
    v = _number(table.get(key, default), f"placement.{key}", path, True)
    if v > 1:
        raise RomoError(f"placement.{key} must be 0..1, got {v}", path)
    return v


def _placement(table, path, marker_names=()) -> dict:
    """The optional [placement] table (see README.md beside this file), checked."""
    if not isinstance(table, dict):
        raise RomoError("placement must be a table", path)
    bad = set(table) - _PLACEMENT_KEYS
    if bad:
        raise RomoError(f"placement: unknown key(s) {sorted(bad)} (expected {sorted(_PLACEMENT_KEYS)})", path)
    out = {"probability": _probability(table, "probability", path)}
    for key, (lo_min, hi_max) in _PLACEMENT_RANGES.items():
        if key in table:
            v = table[key]
            if not isinstance(v, list) or len(v) != 2:
                raise RomoError(f"placement.{key} must be [low, high]", path)
            lo, hi = (_number(x, f"placement.{key}", path) for x in v)
            if not lo_min <= lo <= hi <= hi_max:
                raise RomoError(f"placement.{key} must satisfy {lo_min} <= low <= high <= {hi_max}, got {v}", path)
            out[key] = [lo, hi]
    for key in ("mirrored", "joint_markers"):
        if key in table:
            names = table[key]
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise RomoError(f"placement.{key} must be a list of marker names", path)
            unknown = [n for n in names if n not in marker_names]
            if unknown:
                raise RomoError(f"placement.{key}: unknown marker(s) {unknown}", path)
            out[key] = list(names)
    if "mirrored" in out:
        out["mirror_probability"] = _probability(table, "mirror_probability", path)
    return out if len(out) > 1 else {}


def layout_summary(name_or_path):
    """(marker count, description) of a layout: what the Blender menu and the README show."""
    layout = load_layout(name_or_path)
    parts = {p: layout.parts.count(p) for p in PARTS if p in layout.parts}
    split = " + ".join(f"{n} {p.replace('_', ' ')}" for p, n in parts.items())
    return layout.n_markers, f"{layout.description or layout.name} ({split})"


def load_layout(name_or_path) -> Layout:
    """A bundled layout by name (``"production"``, ``"cmu41"``) or a user's TOML file."""
    if isinstance(name_or_path, Layout):
        return name_or_path
    path = _resolve(name_or_path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise RomoError(f"not valid TOML ({exc})", path) from None
    except OSError as exc:
        raise RomoError(f"cannot read layout ({exc.strerror})", path) from None
    return parse_layout(data, path)


def with_placement_share(layout: Layout, share) -> Layout:
    """``layout`` with its [placement] table drawn for ``share`` of the subjects instead of its
    own probability (None: as it is); training a placement variant's networks, which label only
    takes placed that way, gives every subject that placement."""
    if share is None:
        return layout
    if not 0.0 <= share <= 1.0:
        raise RomoError(f"--placement-share must be in 0..1, got {share}")
    if not layout.placement:
        raise RomoError(f"layout {layout.name!r} has no [placement] table: --placement-share has nothing to draw")
    return replace(layout, placement={**layout.placement, "probability": float(share)})
