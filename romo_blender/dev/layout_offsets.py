"""Measure a new layout's marker offsets from real labelled takes, through a shipped layout's solver.

``python -m romo_blender.dev.layout_offsets --c3d TAKES... --via cmu41 --alias NEW_TO_VIA.toml``

A new marker set that shares most markers with a shipped one (Plug-in Gait with cmu41) has no
solver yet, so its takes are solved with the shipped layout's (the alias file renames the new
set's labels to the shipped names; markers the shipped set has and the takes lack are gaps).
Each marker's offset in its joint's frame is the take's median (``eval placement``'s
measurement, scaled to the reference height), and a marker's offset for the new layout is the
median over the takes that have it, takes of one ``--group`` (a lab) counted once. On CMU 85_02
through cmu41 the same measurement lands within about 1 cm of cmu41's own offsets.
"""

import argparse
import json
import os
import sys
import warnings

import numpy as np

from ..body.label_match import read_alias_file
from ..body.layouts import load_layout
from ..errors import RomoError
from ..io.c3d_io import c3d_paths
from .evaluation.placement import real_offsets


def measure(paths, via, aliases, up_axis="auto"):
    """{file name: [M, 3] offsets of the ``via`` layout's markers (NaN where the take lacks one)}."""
    return {os.path.basename(p): real_offsets(p, via, aliases, up_axis)[0] for p in paths}


def combined(per_take: dict, groups) -> np.ndarray:
    """Median over groups of the per-group medians [M, 3] (a group: takes whose name starts with
    one of ``groups``; every other take is its own group)."""
    bins = {}
    for name, off in per_take.items():
        key = next((g for g in groups if name.startswith(g)), name)
        bins.setdefault(key, []).append(off)
    with warnings.catch_warnings():  # a marker no take of a group has stays NaN there
        warnings.simplefilter("ignore", RuntimeWarning)
        meds = [np.nanmedian(np.stack(v), 0) for v in bins.values()]
        return np.nanmedian(np.stack(meds), 0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m romo_blender.dev.layout_offsets", description=__doc__.split("\n")[0])
    ap.add_argument("--c3d", nargs="+", required=True, help="labelled takes of the new marker set (files or folders)")
    ap.add_argument("--via", default="cmu41", help="shipped layout whose solver measures them (default cmu41)")
    ap.add_argument("--alias", help="TOML [aliases]: the takes' names -> the via layout's names")
    ap.add_argument("--group", default="", help="comma list of file-name prefixes that are one lab each")
    ap.add_argument("--up-axis", default="auto", choices=("auto", "Y", "Z"), help="the takes' up axis (as the import's)")
    ap.add_argument("--json", help="write {marker: offset} (via layout's names) here")
    args = ap.parse_args(argv)
    try:
        via = load_layout(args.via)
        aliases = read_alias_file(args.alias, via) if args.alias else None
        per_take = measure(c3d_paths(args.c3d), via, aliases, args.up_axis)
    except RomoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    off = combined(per_take, [g for g in args.group.split(",") if g])
    back = {v: k for k, v in (aliases or {}).items()}
    result = {}
    for m, name in enumerate(via.names):
        shown = back.get(name, name)
        if np.isfinite(off[m]).all():
            result[shown] = [round(float(x), 4) for x in off[m]]
        print(f"{shown:6s} ({name:5s}) via {via.offsets[m].round(4).tolist()} -> "
              f"{result.get(shown, 'no take has it')}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"takes": sorted(per_take), "via": via.name, "offsets": result}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
