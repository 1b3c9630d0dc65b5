"""Placement variants: networks of a layout trained for another lab's marker placement, chosen
per take by how well the take's points fit them.

A studio places a body set its own way every day; another lab puts the same names elsewhere
on the bone (thigh markers low, wrist markers turned). One network trained on both placements
labels each less well than a network trained on one (on studio-placed validation takes the
production body network fine-tuned on both lost 0.24 F1). So the shipped networks stay the
studio's, and a variant's networks label a take only where its points clearly fit them better.

A variant is a folder ``<models>/variants/<name>/`` holding ``<layout>_<stage>.onnx`` files for
the stages it replaces (a stage it lacks is the shipped one) and ``variant.json``:
``{"layouts": [...], "fit_gain": g, "about": "..."}``. The fit of a set of networks is the
mean matched (non-null) probability of the body points (``networks.body_fit``) over 48 probe
frames spread across the take; a variant is chosen when its fit beats the shipped networks'
by more than ``fit_gain`` (the best such variant, if several).

A variant may hold a ``rom/`` folder: networks for range-of-motion takes of that placement
(``label_capture(rom=True)``), which come before the variant's own where the take is a ROM.
A ROM moves every joint through its range, poses the performance-trained networks saw
little of; the calibration learns the performer's placement from it, so a label wrong there
is wrong in every take solved with the subject. The probe still chooses between the shipped
networks and the variants as for any take.
"""

import json
import os
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence

from ..errors import RomoError
from ..parallel import map_threads

VARIANTS = "variants"  # the sub-folder of a model folder holding the variants
ROM = "rom"  # a variant's sub-folder holding its networks for range-of-motion takes
# frames spread over the take the fits are measured on (on validation takes 24 already told
# the placements apart: the fit gains with 24, 48 and 96 probes differed by < 0.007)
PROBE_FRAMES = 48
# the candidates' fits on two threads, each network call on one (the probe's 48 frames are one
# onnxruntime call): the choice 0.10 -> 0.06 s of a take, the same fits
FIT_THREADS = 2


@dataclass(frozen=True)
class Variant:
    name: str
    folder: str
    fit_gain: float  # chosen when its fit beats the shipped networks' by more than this
    about: str = ""


@dataclass(frozen=True)
class Choice:
    """Which networks labelled a take: ``variant`` None for the shipped ones, and each
    candidate's probe fit (``"shipped"`` and every variant's name)."""
    variant: Optional[str]
    fits: dict
    rom: bool = False  # the variant's ROM networks labelled the take (a take called a ROM)
    rom_ready: bool = False  # the chosen variant has ROM networks (rom/), used or not

    def note(self) -> str:
        fits = ", ".join(f"{k} {v:.3f}" for k, v in self.fits.items())
        if self.variant is None:
            return f"labelled by the shipped networks (probe fit: {fits})"
        which = "range-of-motion networks" if self.rom else "networks"
        return (f"the markers are placed as another lab places them: labelled by the '{self.variant}' "
                f"placement {which} (probe fit: {fits})")


def _search_dirs(model_dir) -> List[str]:
    from ..constants import MODEL_DIR
    if model_dir is None:
        return [MODEL_DIR]
    return [model_dir] if isinstance(model_dir, str) else list(model_dir)


def variants_for(layout_name: str, model_dir=None) -> List[Variant]:
    """The variants of ``layout_name`` under the (first) model folder, sorted by name."""
    root = os.path.join(_search_dirs(model_dir)[0], VARIANTS)
    if not os.path.isdir(root):
        return []
    found = []
    for name in sorted(os.listdir(root)):
        card = os.path.join(root, name, "variant.json")
        if not os.path.isfile(card):
            continue
        try:
            with open(card) as f:
                info = json.load(f)
            gain = float(info["fit_gain"])
            layouts = list(info["layouts"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise RomoError(f"bad placement variant card ({exc})", card) from None
        if layout_name in layouts:
            found.append(Variant(name, os.path.join(root, name), gain, str(info.get("about", ""))))
    return found


def rom_folder(variant: Optional[Variant]) -> Optional[str]:
    """The variant's folder of networks for range-of-motion takes (None where it has none)."""
    folder = None if variant is None else os.path.join(variant.folder, ROM)
    return folder if folder is not None and os.path.isdir(folder) else None


def with_variant(model_dir, variant: Optional[Variant], rom: bool = False):
    """The model folders to search, in order, for a take labelled with ``variant`` (``rom``: a
    range-of-motion take, the variant's ROM networks first where it has them)."""
    dirs = _search_dirs(model_dir)
    if variant is None:
        return dirs
    rom_dir = rom_folder(variant) if rom else None
    return ([rom_dir] if rom_dir else []) + [variant.folder] + dirs


def choose(variants: Sequence[Variant], fit_of: Callable[[Optional[Variant]], float]) -> Choice:
    """The variant whose fit (``fit_of(variant)``; None: the shipped networks) beats the
    shipped networks' by more than its fit_gain, the largest such margin first; else None.
    The fits are measured side by side (FIT_THREADS)."""
    base, *others = map_threads(fit_of, [None, *variants], FIT_THREADS)
    fits = {"shipped": base}
    best, margin = None, 0.0
    for v, fit in zip(variants, others):
        fits[v.name] = fit
        if fit - base > v.fit_gain and fit - base - v.fit_gain > margin:
            best, margin = v, fit - base - v.fit_gain
    return Choice(best.name if best else None, {k: round(float(f), 4) for k, f in fits.items()})


def variant_named(name: str, layout_name: str, model_dir=None) -> Optional[Variant]:
    """A variant by name ("shipped": None), refused where the layout has none of that name."""
    if name == "shipped":
        return None
    known = variants_for(layout_name, model_dir)
    for v in known:
        if v.name == name:
            return v
    names = ", ".join(["shipped"] + [v.name for v in known])
    raise RomoError(f"no placement variant {name!r} for layout {layout_name!r} (there are: {names})")


def variant_note(choice: Optional[Choice]) -> str:
    """The report's line for a take a variant labelled ("" for the shipped networks)."""
    return choice.note() if choice is not None and choice.variant else ""


def rom_hint(choice: Optional[Choice]) -> str:
    """For a take labelled as a performance take by a variant that has ROM networks: the line a
    calibration from it shows (its ROM would label better as one); "" otherwise."""
    if choice is None or not choice.rom_ready or choice.rom:
        return ""
    return (f"this take was labelled as a performance take by the '{choice.variant}' placement networks, "
            "which have range-of-motion networks: for a ROM, tick ROM Take (process --rom) and label it "
            "again before calibrating")


def placement_summary(choice: Optional[Choice]) -> Optional[dict]:
    """The report's ``placement`` entry: the networks that labelled the take and the probe
    fits they were chosen by (None for a layout without variants)."""
    if choice is None:
        return None
    return {"networks": choice.variant or "shipped", "fits": dict(choice.fits), "rom_networks": choice.rom}
