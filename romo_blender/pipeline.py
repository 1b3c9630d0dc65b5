"""One take through every stage, without Blender: read -> label (networks + tracklets) ->
drop unsure labels -> layout-order markers -> fill and solve.

In: a C3D path (or a Capture), a layout, TrackletParams and SolveParams. Out: a TakeResult
holding each stage's output, for the process command's files, the .blend and evaluation.
"""

import time
from dataclasses import dataclass, field
from typing import Callable, Dict, Optional

import numpy as np

from .body.layouts import Layout, load_layout
from .io.c3d_io import read_c3d
from .io.capture import Capture
from .labelling.labelled_take import DEFAULT_NULL_THRESHOLD, LabelledTake, assemble, drop_unsure
from .labelling.networks import label_capture, through_tracklets, tracklet_defaults
from .solving.gap_fill import capture_markers
from .solving.params import SolveParams
from .solving.solve import SolveResult, recreated_markers, resolve_frames, solve_capture
from .solving.solver_choice import choice_name, solver_for
from .tracking.subject_check import SubjectCheckParams, subject_relabel
from .tracking.tracklets import TrackletParams, fixes_array
from .tracking.votes import FIX_NONE

# subject check passes (each a solve of the take; they stop once one changes nothing): on
# validation takes with hand errors (sessions 8112-8124) four mended more than two, as
# much or more on every take (hand label F1 98.11 -> 98.39 on the worst; 8100-8104: two
# over one), see the README's subject calibration section
SUBJECT_CHECK_PASSES = 4


@dataclass
class TakeResult:
    raw: Capture  # the take as read
    layout: Layout
    labels: np.ndarray  # [T, P] int: layout label per raw column, -1 = null (unsure ones dropped)
    confidence: np.ndarray  # [T, P] the labelling's confidence per raw column
    tracklet_ids: Optional[np.ndarray]  # [T, P] tracklet of each sample (None per frame)
    take: LabelledTake  # layout-order markers and the unlabelled columns
    solved: Optional[SolveResult] = None  # None when not solved
    timings: Dict[str, float] = field(default_factory=dict)  # read_s, label_s, solve_s
    take_swaps: list = field(default_factory=list)  # tracking.take_check.TakeSwap the labelling made
    hands: bool = True  # False: no finger markers were found, the body network labelled every point
    placement: Optional[object] = None  # placement_variants.Choice: which networks labelled the take
    subject_changed: int = 0  # samples the subject check relabelled (0 without a subject)

    @property
    def present(self) -> np.ndarray:
        """[T, M] bool: labelled markers found per frame."""
        return np.isfinite(self.take.markers.positions[..., 0])

    def markers_present_percent(self) -> float:
        return round(100 * float(self.present.mean()), 3)


def process_take(source, layout, tracklet_params: Optional[TrackletParams] = None,
                 solve_params: Optional[SolveParams] = None, per_frame: bool = False,
                 null_threshold: float = DEFAULT_NULL_THRESHOLD, solve: bool = True,
                 on_labelled: Optional[Callable[[TakeResult], None]] = None,
                 allow_truncated: bool = False,
                 progress: Optional[Callable[[str, Optional[float]], None]] = None, subject=None,
                 hands="auto", placement: str = "auto", rom: bool = False, up_axis: str = "auto") -> TakeResult:
    """``source``: a C3D path or a Capture. ``on_labelled(result)`` runs before the solve (the
    process command stages the labelled C3D there). ``allow_truncated``: read a file holding
    fewer frames than its header declares (``raw.frames_declared`` keeps the header's count).
    ``progress(stage, fraction)`` is called as the take moves on: ``reading``, ``labelling``
    (fraction of frames, per network chunk), ``tracklets``, ``solving`` (fraction of its
    steps); fraction None where a stage has no measure. ``subject``: a calibrated performer
    (io.subject_file.SubjectFile): the labels are checked against it (subject_check, stage
    ``checking labels``) and the solve uses it. ``hands``, ``placement``, ``rom``: as
    ``label_capture``'s; ``up_axis``: as ``read_c3d``'s."""
    progress = progress or (lambda stage, fraction: None)
    timings = {}
    t = time.perf_counter()
    progress("reading", None)
    raw = read_c3d(source, allow_truncated=allow_truncated, up_axis=up_axis) if not isinstance(source, Capture) \
        else source
    timings["read_s"] = time.perf_counter() - t
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    t = time.perf_counter()
    progress("labelling", 0.0)
    result = label_capture(raw, layout, per_frame=True, hands=hands, placement=placement, rom=rom,
                           progress=lambda done, total: progress("labelling", done / total))
    if not per_frame:  # label_capture's own tracklet step, called here to report it as a stage
        progress("tracklets", None)
        result = through_tracklets(raw, result, tracklet_params or tracklet_defaults(layout), None, layout)
    timings["label_s"] = time.perf_counter() - t
    t = time.perf_counter()
    labels, confidence, solved, changed = final_labels(
        raw, result, layout, null_threshold, subject, solve_params,
        progress=lambda done, total: progress("checking labels", done / total))
    if subject is not None:
        timings["subject_check_s"] = time.perf_counter() - t
    take = assemble(raw, labels, layout.names, confidence)
    out = TakeResult(raw, layout, labels, confidence, result.tracklet_ids, take, timings=timings,
                     take_swaps=result.take_swaps, hands=result.hands, placement=result.placement,
                     subject_changed=changed)
    if on_labelled is not None:
        on_labelled(out)
    if solve and solved is not None:
        out.solved = solved  # the check's solve is of these labels
    elif solve:
        t = time.perf_counter()
        progress("solving", 0.0)
        out.solved = solve_capture(take.markers, layout, solve_params, subject=subject,
                                   placement=choice_name(result.placement),  # the labelling's choice
                                   progress=lambda done, total: progress("solving", done / total))
        timings["solve_s"] = time.perf_counter() - t
    return out


def final_labels(raw: Capture, result, layout: Layout, null_threshold: float, subject=None, solve_params=None,
                 fixes=None, progress=None):
    """A labelling's result as the artist gets it: unsure labels dropped, then, with a
    ``subject``, checked against it (subject_check; ``fixes`` stay). Returns labels [T, P],
    confidences, the subject solve of those labels (None without a subject) and how many samples the check
    relabelled."""
    labels = drop_unsure(result.labels, result.confidence, null_threshold)
    if subject is None:
        return labels, result.confidence, None, 0
    locked = None if fixes is None else fixes_array(fixes, labels.shape, layout.n_markers) != FIX_NONE
    checked, confidence, solved = subject_check(raw, labels, result.confidence, layout, subject, solve_params,
                                                placement=choice_name(result.placement),
                                                locked=locked, progress=progress)
    return checked, confidence, solved, int((checked != labels).sum())


def subject_check(raw: Capture, labels: np.ndarray, confidence: np.ndarray, layout: Layout, subject,
                  solve_params=None, passes: int = SUBJECT_CHECK_PASSES,
                  params: Optional[SubjectCheckParams] = None, locked=None, progress=None, placement: str = "auto"):
    """Labels [T, P] checked against a calibrated subject (tracking.subject_check): the take
    solved with the subject, every sample held to the marker the solve re-creates, up to
    ``passes`` times, each later pass on a solve of only the frames around what the last one
    changed (solve.resolve_frames), then, where labels changed, the whole take solved once
    more (the stitched solve was as good for the next pass's places, not as a result:
    validation take 8112:0 hand MPJRE 2.51 stitched, 1.99 whole); ``locked`` [T, P] samples
    (the artist's fixes) stay. Returns the labels, their confidences (the check's where it
    relabelled) and the subject solve of those labels. ``placement``: the solver's (solver_choice;
    process passes the labelling's choice on)."""
    progress = progress or (lambda done, total: None)
    markers = assemble(raw, labels, layout.names).markers
    model, _ = solver_for(capture_markers(markers, layout)[0], layout, None, placement)
    solved = solve_capture(markers, layout, solve_params, model=model,
                           subject=subject, progress=lambda done, total: progress(done, (passes + 1) * total))
    relabelled = False
    for k in range(passes):
        pred = recreated_markers(solved, layout, subject.marker_offsets)
        new, changed, conf = subject_relabel(raw.positions, labels, pred, params, locked)
        if not changed.any():
            break
        labels, confidence, relabelled = new.astype(labels.dtype), np.where(changed, conf, confidence), True
        if k + 1 < passes:  # the next pass's places
            solved = resolve_frames(solved, assemble(raw, labels, layout.names).markers, layout, changed.any(1),
                                    subject, solve_params, model,
                                    progress=lambda done, total: progress((k + 1) * total + done, (passes + 1) * total))
    if relabelled:  # the stitched solve served the passes' places; the take's is whole
        solved = solve_capture(assemble(raw, labels, layout.names).markers, layout, solve_params, model=model,
                               subject=subject, progress=lambda done, total: progress(passes * total + done,
                                                                                      (passes + 1) * total))
    return labels, confidence, solved
