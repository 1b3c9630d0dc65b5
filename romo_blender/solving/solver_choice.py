"""Which solver networks solve a take: the shipped solver, or a placement variant's.

A placement variant (labelling.placement_variants) may hold a solver trained on its lab's
placement (``solve_<layout>.onnx`` in its folder). The labelling's probe decides: a take whose
points fit the variant's labelling networks clearly better than the shipped ones is solved with
the variant's solver, every other take with the shipped one, so a studio-placed take is solved
bit for bit as before. A solver network reads the markers' positions; where a lab puts the thigh
marker low and the hand markers round the hand, the shipped solver's joints land centimetres off
(generated other-lab takes: body 1.2-2.2 cm against 0.3-0.45 on studio-placed ones).
"""

import os
from typing import Optional

import numpy as np

from ..labelling.placement_variants import Choice, variants_for


def solver_variants(layout, model_dir=None) -> list:
    """The layout's placement variants that hold a solver of their own."""
    return [v for v in variants_for(layout.name, model_dir)
            if os.path.isfile(os.path.join(v.folder, f"solve_{layout.name}.onnx"))]


def solver_folders(positions: np.ndarray, layout, model_dir=None, placement: str = "auto"):
    """(model folders to load the solver from, Choice or None) for a labelled take's markers
    [T, M, 3] (NaN = missing): ``placement`` "auto" lets the probe choose as the labelling does,
    "shipped" or a variant's name forces it (the labelling's own choice, passed on)."""
    from ..labelling.networks import finger_markers_present, placement_networks
    if placement == "auto" and not solver_variants(layout, model_dir):
        return model_dir, None
    pos = np.asarray(positions, np.float32)
    vis = np.isfinite(pos).all(-1)
    return placement_networks(np.where(vis[..., None], pos, np.nan), vis, layout, model_dir,
                              finger_markers_present(pos, layout, model_dir), placement)


def choice_name(choice: Optional[Choice]) -> str:
    return "shipped" if choice is None or choice.variant is None else choice.variant


def solver_for(positions: np.ndarray, layout, model_dir=None, placement: str = "auto"):
    """(SolverModel, "shipped" or the variant's name) for a labelled take's markers (solver_folders)."""
    from .solve import SolverModel
    folders, choice = solver_folders(positions, layout, model_dir, placement)
    return SolverModel(layout, folders), choice_name(choice)
