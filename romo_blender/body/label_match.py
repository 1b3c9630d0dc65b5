"""A labelled file's names against a layout: which markers it has, which it lacks, which of its
names the layout does not know, and which shipped layout it is closest to.

Names go through the layout's ``[aliases]`` table (and a caller's extra table, ``--alias``)
first, so a studio's ``L_Knee`` is the layout's ``LKNE``. Unlabelled points (``*N``, empty
names) are no one's markers and never count as foreign.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Optional

from .layouts import Layout, available_layouts, load_layout

SHOWN = 8  # names listed in a message before "..."


def marker_name(label: str, layout: Layout, extra: Optional[Dict[str, str]] = None) -> Optional[str]:
    """The layout's marker a file label stands for, or None; a label in other letter case
    (``lkne``, which some labs write) stands for the marker of that name."""
    name = (extra or {}).get(label) or layout.aliases.get(label, label)
    if name in layout.names:
        return name
    return {n.upper(): n for n in layout.names}.get(str(name).upper())


def read_alias_file(path, layout) -> Dict[str, str]:
    """{file name: layout marker name} from a TOML file's [aliases] table (or its top level),
    checked like a layout's own table."""
    import tomllib

    from ..errors import RomoError
    from .layouts import parse_aliases
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise RomoError(f"cannot read ({exc.strerror})", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise RomoError(f"not valid TOML ({exc})", path) from None
    return parse_aliases(data.get("aliases", data), layout.names, layout.name, path)


def studio_names(layout: Layout, extra: Optional[Dict[str, str]]) -> List[str]:
    """The layout's marker names as a studio's alias table calls them (its first name for each),
    for writing files back in the studio's names."""
    back = {}
    for alias, name in (extra or {}).items():
        back.setdefault(name, alias)
    return [back.get(n, n) for n in layout.names]


def _unlabelled(label: str) -> bool:
    return not label or label.startswith("*")


@dataclass
class LabelMatch:
    layout: Layout
    found: List[str] = field(default_factory=list)  # layout markers the file has
    missing: List[str] = field(default_factory=list)  # layout markers it lacks
    foreign: List[str] = field(default_factory=list)  # file labels the layout does not know

    @property
    def share(self) -> float:
        """Of the layout's markers and the file's own names together, the share they have in common."""
        union = len(self.found) + len(self.missing) + len(self.foreign)
        return len(self.found) / union if union else 0.0


def match_labels(labels, layout, extra=None) -> LabelMatch:
    layout = load_layout(layout)
    found, foreign = [], []
    for label in dict.fromkeys(labels):
        if _unlabelled(label):
            continue
        name = marker_name(label, layout, extra)
        (found if name else foreign).append(name or label)
    found = list(dict.fromkeys(found))
    return LabelMatch(layout, found, [n for n in layout.names if n not in found], foreign)


def closest_layout(labels, extra=None) -> LabelMatch:
    """The shipped layout sharing the most with the file's names."""
    return max((match_labels(labels, name, extra) for name in available_layouts()), key=lambda m: m.share)


def _names(items) -> str:
    return ", ".join(items[:SHOWN]) + (f" and {len(items) - SHOWN} more" if len(items) > SHOWN else "")


def mismatch_message(labels, layout, extra=None) -> Optional[str]:
    """None when the file's names are the layout's; else one line saying what differs, with the
    closest shipped layout where that is another one."""
    m = match_labels(labels, layout, extra)
    if not m.missing and not m.foreign:
        return None
    parts = [f"the file's labels hold {len(m.found)} of the {m.layout.n_markers} markers of layout {m.layout.name}"]
    if m.missing:
        parts.append(f"missing {_names(m.missing)}")
    if m.foreign:
        parts.append(f"not in the layout: {_names(m.foreign)}")
    text = "; ".join(parts)
    best = closest_layout(labels, extra)
    if best.layout.name != m.layout.name and best.share > m.share:
        text += (f"; closest shipped layout: {best.layout.name} ({len(best.found)} of its "
                 f"{best.layout.n_markers} markers)")
    return text
