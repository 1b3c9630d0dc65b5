"""A take's numbers for its report, the same from ``process`` and from the sidebar: how
much the labelling found, what the solve filled, flipped and left out, and the warnings."""

from typing import List, Optional

import numpy as np

from ..labelling.labelled_take import LabelledTake
from .solve import SolveResult, flip_frames, hands_note, marker_residuals

HINT_SHARE = 0.6  # the other layout shares this much of the names (found / all names)...
HINT_MARGIN = 0.2  # ...and this much more than the chosen one


def labelling_summary(take: LabelledTake) -> dict:
    present = take.markers.visible
    return {
        "markers_present_percent": round(100 * float(present.mean()), 3) if present.size else 0.0,
        "mean_confidence": round(float(np.nanmean(take.confidence)), 4) if present.any() else None,
        "unlabelled_trajectories": take.unlabelled.n_points,
    }


def solve_summary(res: SolveResult, layout) -> dict:
    """Residual (mm), samples filled, flip frames, the samples left out as likely mislabels,
    in all and per marker (only markers with any), and the hands solved without finger markers."""
    resid = marker_residuals(res, layout)
    outliers = res.outliers if res.outliers is not None else np.zeros((res.n_frames, len(layout.names)), bool)
    per_marker = outliers.sum(axis=0)
    return {
        "marker_residual_mm": round(1000 * float(np.nanmean(resid)), 2) if np.isfinite(resid).any() else None,
        "filled_samples": int(res.filled.sum()) if res.filled is not None else 0,
        "flip_frames": flip_frames(res),
        "outlier_samples": int(outliers.sum()),
        "outlier_markers": {n: int(c) for n, c in zip(layout.names, per_marker) if c},
        "hands_from_body": list((res.metrics or {}).get("hands_from_body", [])),
        "solver": (res.metrics or {}).get("solver", "given"),  # shipped, or a placement variant's (solver_choice)
        "solve_note": hands_note(res),
    }


def take_warnings(source: str, capture, take_swaps, layout=None, hands: bool = True,
                  placement_note: str = "") -> List[str]:
    """The report's warning lines: each whole-take move the take-level checks made
    (take_check.TakeSwap), a take of a layout with hands labelled without its hand networks
    (``hands`` False: no finger markers found), a take labelled by a placement variant's
    networks (``placement_note``, placement_variants.Choice.note), a file holding fewer frames
    than its header declares, and, with ``layout``, a file whose own labels are another
    shipped layout's."""
    from ..labelling.networks import FINGERLESS_NOTE
    from ..tracking.take_check import check_messages
    lines = [f"{source}: {text}" for _, text in check_messages(take_swaps)]
    if not hands:
        lines.append(f"{source}: {FINGERLESS_NOTE}")
    if placement_note:
        lines.append(f"{source}: {placement_note}")
    if capture.truncated:
        lines.append(f"{source}: {capture.truncation_note()}; processed what is there")
    hint = layout_hint(capture.labels, layout) if layout is not None else None
    if hint:
        lines.append(f"{source}: {hint}")
    return lines


def layout_hint(labels, layout) -> Optional[str]:
    """A line where the file's labels are clearly another shipped layout's than ``layout``
    (a labelled Plug-in Gait take labelled again as production), else None. Raw captures'
    unnamed points match no layout and say nothing."""
    from ..body.label_match import closest_layout, match_labels
    best = closest_layout(labels)
    if best.layout.name == layout.name or best.share < HINT_SHARE:
        return None
    ours = match_labels(labels, layout)
    if best.share < ours.share + HINT_MARGIN:
        return None
    return (f"the file's labels are layout {best.layout.name}'s ({len(best.found)} of its "
            f"{best.layout.n_markers} markers), labelled here as {layout.name} ({len(ours.found)} of "
            f"{layout.n_markers}): choose layout {best.layout.name} (--layout {best.layout.name})")
