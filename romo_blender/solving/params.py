"""The solve's options, one name and one default each: the sidebar settings, the ``solve`` and
``process`` commands, the Solve operator and ``solve_capture`` all read this dataclass."""

from dataclasses import dataclass

from ..errors import RomoError

# Longest gap (frames) filled before solving; longer ones stay gaps the networks see as missing.
MAX_FILL_GAP = 60
# A measured marker this far (m) from the one the solve re-creates is taken for a mislabel
# (real takes: 0.6-0.7 cm mean residual) and left out of another pass over its frames. CMU
# 85_02 labelled by the networks: 2 passes at 5 cm cut the flip frames 69 -> 27 (residual
# 1.96 -> 0.68 cm) with the earlier labellers and 32 -> 22 with the retrained ones; with the
# file's labels 11 samples go and the flip frames stay at 2 (4 cm dropped sound markers in
# its flip and made 4 more).
OUTLIER_DISTANCE = 0.05


@dataclass
class SolveParams:
    """Solve options (field names are the sidebar settings' property names).

    max_fill_gap: longest gap (frames) filled before solving (gap_fill).
    repair_flips: short rotation spikes of the per-frame solve are replaced by slerps of
        their sound neighbours, and joints no marker sees turn no faster than joints do
        (flip_repair).
    finger_hinges: joints turn only about their anatomical axes (skeleton.JOINT_DOF: finger
        hinges, knuckles without a turn about the bone) in the IK and the refinement (off by
        default: on takes through the labeller the hinges jump more in noisy hand sections).
    finger_limits: the refinement keeps the four fingers' joints in the skeleton's limit
        boxes (no finger bent backwards or sideways; on by default).
    finger_coupling: the refinement pulls each finger's end joint toward two thirds of its
        middle joint's flexion, as free fingers move (solve.DISTAL_SD_DEG; on by default).
    outlier_distance: metres; measured markers further than this from the solve are left
        out as mislabels and their frames solved again (0 = off).
    fill: fill gaps at all (off: the networks see every gap as missing).
    fk_correction: the hybrid IK's FK correction (off: the paper's ablation).
    """

    max_fill_gap: int = MAX_FILL_GAP
    repair_flips: bool = True
    finger_hinges: bool = False
    finger_limits: bool = True
    finger_coupling: bool = True
    outlier_distance: float = OUTLIER_DISTANCE
    fill: bool = True
    fk_correction: bool = True

    def check(self):
        if not self.outlier_distance >= 0:
            raise RomoError(f"the outlier distance must be >= 0 metres (0 = off), got {self.outlier_distance}")


def add_solve_arguments(p) -> None:
    """The solve's command-line flags that ``solve`` and ``process`` share (SolveParams fields;
    ``solve_params_from_args`` reads them back)."""
    p.add_argument("--no-flip-repair", action="store_true",
                   help="keep short rotation flips of the per-frame solve (default: repaired, see flip_repair)")
    p.add_argument("--finger-hinges", action="store_true",
                   help="finger joints turn only as hands do: knuckles without a turn about the bone, the "
                        "other finger joints hinges (default: every axis free)")
    p.add_argument("--no-finger-limits", action="store_true",
                   help="let the refinement turn finger joints outside the skeleton's limit boxes (default: "
                        "kept in them, no finger bent backwards or sideways)")
    p.add_argument("--no-finger-coupling", action="store_true",
                   help="let each finger's end joint bend on its own in the refinement (default: pulled toward "
                        "2/3 of its middle joint's flexion, as free fingers move)")
    p.add_argument("--outlier-distance", type=float, default=OUTLIER_DISTANCE, metavar="M",
                   help=f"a labelled marker further than this (m) from the solved one is taken for a mislabel, "
                        f"left out and its frames solved again (default {OUTLIER_DISTANCE}; 0 = off)")


def solve_params_from_args(args, **fields) -> SolveParams:
    """SolveParams from ``add_solve_arguments``' flags, with the other ``fields`` given."""
    return SolveParams(repair_flips=not args.no_flip_repair, finger_hinges=args.finger_hinges,
                       finger_limits=not args.no_finger_limits, finger_coupling=not args.no_finger_coupling,
                       outlier_distance=args.outlier_distance, **fields)
