"""Tracklets: the temporal stage of RoMo labelling (paper: "Tracklet Generation
and Labeling"). Per-frame labels become per-tracklet labels.

Inputs are plain arrays so any per-frame labeller plugs in:

- positions   float32 [T, P, 3] metres, NaN for absent slots (``Capture.positions``)
- features    float32 [T, P, F] per-point network features, or None (positions only)
- confidences float32 [T, P, N+1] label scores per point, last column = null
- frame_rate  Hz

Features and confidences may be float16 to halve their memory (a 10-minute
120 Hz take with 90 points and 90 labels holds 2.4 GB of float32 confidences),
and the confidences anything whose ``take(rows, axis=0)`` reads rows of the
flattened [T * P, N+1] array (the labelling keeps each point's most probable
labels: labelling.top_scores.TopScores, 0.17 GB for that take); they are read in
cache-sized blocks and computed in float32, never copied.
Values at absent slots are never read.

Pipeline: ``build_tracklets`` (graph + greedy K-partite clustering, see
``tracklet_graph``), then ``label_tracklets`` adds splitting at persistent
label changes and at conflicting fixes, L-q scoring and per-frame conflict
resolution (``tracklet_labels``).
"""

import argparse
from dataclasses import dataclass, replace
from typing import Mapping, Optional, Tuple, Union

import numpy as np

from ..constants import REFERENCE_RATE
from ..errors import RomoError
from .graph import FeatureCosine, Nodes, chain_ids, flatten_nodes, link_chains
from . import rare_labels
from .rigid_check import RigidParams, rigid_relabel
from .take_check import THRESHOLD as TAKE_CHECK_THRESHOLD
from .votes import (FIX_NONE, apply_cuts, fix_cuts, node_argmax, normalised_scores, resolve_conflicts, split_cuts,
                    tracklet_scores)

Fixes = Union[None, np.ndarray, Mapping[Tuple[int, int], int]]


@dataclass
class TrackletParams:
    """Tracklet parameters. Frame counts and th_pos are given for a 120 Hz
    capture and scaled to the take's rate, so one setting means the same
    motion at 60, 120 or 240 Hz.

    lambda_fet: metres. Weight of the feature distance in the edge weight
        w = |p_i - p_j| + lambda_fet * (1 - cos(f_i, f_j)); with 0.2 a cosine
        distance of 0.1 costs as much as 2 cm. Distances enter w as metres per
        120 Hz frame step (distance * rate / 120). 0 ignores the features
        (positions only, th_fet unused).
    th_pos: metres per 120 Hz frame step; edges longer than
        th_pos * (120 / rate) * gap are dropped. 0.08 m allows 9.6 m/s (fast
        hands and feet: samples/sample_production.c3d reaches 8 m/s at its 99th
        percentile, and with 0.05 m breaks into 5x as many tracklets). With
        ``motion`` the length is measured from the point's predicted position,
        so it bounds the change of speed where a velocity is known.
    th_fet: cosine distance in [0, 2]; edges between less similar features are dropped.
    q: L-q norm of the tracklet confidences; 0 = voting, 1 = sum.
    window: largest frame gap an edge may bridge, in 120 Hz frames
        (1 = adjacent frames only; 4 bridges occlusions of up to 3 frames).
    split_run: a tracklet is cut where its per-frame labels change for good
        to another label held for at least this many 120 Hz frames; a burst
        that returns to the first label, or a null run, is not a change
        (0 = never cut).
    candidates: labels per tracklet tried in a per-frame conflict.
    motion: link adjacent frames against constant-velocity predictions
        (position term = prediction residual), each point moved by its step
        from its previous-frame namesake under the per-frame labels: a hand
        that moves further in a frame than its markers are apart (CMU 85_02's
        take-off, 8-10 cm per frame with wrist markers 5 cm apart) no longer
        swaps them (CMU 85_02 tracklets 99.81 -> 99.99; synthetic seeds
        1000-1019 at 1200 frames: production body / hand 99.60 / 98.76 ->
        99.67 / 98.93, grab 98.91 / 95.42 -> 98.97 / 95.79). Without labels
        (``build_tracklets`` alone) the velocities come from a first, plain
        linking pass, which doubles the clustering time.
    rigid: check the labels against the take's rigid marker pairs afterwards
        (``rigid_relabel``): a sample off its partners' distances by more than
        rigid_release metres (median) is released, and open points take open
        labels whose partners they fit within rigid_accept metres. It mends the
        body / hand border errors the networks make (held-out seeds 1000-1019,
        tracklet F1: production body 99.62 -> 99.91, hand 99.46 -> 99.72; grab
        99.15 -> 99.56, 97.45 -> 98.63; HDM05 95.64 -> 96.31).
        With it, labels held in few frames are checked too: a minor label's
        tracklet that runs on into a steady label's path takes it (``rare_labels``),
        and a rare label's samples are open to the others' pairs (README, reduced sets).
    take_check: after the rigid check, look for labels swapped for the whole take
        against the layout's anatomy (``take_check``; needs the layout, so it runs in
        ``labelling.through_tracklets``): a pair whose distance ordering contradicts
        the template by more than take_check_threshold (-1..1 agreement) is swapped.
    absent_check: before that, a label no point carries for the whole take takes the
        points of a neighbouring label that fit its place on the body clearly better
        (``absent_labels``; a reduced set's knee marker labelled as its absent shank marker).
    empty_fill: then an unlabelled tracklet that keeps an empty body label's distances to
        its segment partners takes that label where no point carries it (``empty_labels``;
        another lab's hand marker left null among the finger markers); and a label held by
        points that do not move with its segment goes to the unlabelled tracklet that does
        (``contested_labels``; a neighbour's marker or a ghost holding it).
    segment_check: then two neighbours on adjacent segments (the elbow's upper-arm and
        forearm markers) whose labels each move with the other's segment over the whole take
        are exchanged (``segment_swaps``).
    """

    # th_fet from `eval sweep --seeds 2000-2009 --lambda-fet 0.2,0.4,0.8,1.6 --th-fet 0.3,0.5,1.0`
    # with the shipped models (objective 97.52 vs 97.19 for 0.5); the rest from earlier sweeps
    # (README, "Tracklet parameters"). Features change with each retrained model: re-sweep then.
    lambda_fet: float = 0.2
    th_pos: float = 0.08
    th_fet: float = 0.3
    q: float = 1.0
    window: int = 4
    split_run: int = 20
    candidates: int = 4
    motion: bool = True
    rigid: bool = True
    rigid_release: float = RigidParams.release  # one source for the check's defaults
    rigid_accept: float = RigidParams.accept
    # Off by default: on held-out production seeds 9000-9019 it made one wrong swap (seed 9005,
    # LMT1/RMT1: body F1 99.94 -> 99.76) though it made none on the validation takes.
    take_check: bool = False
    take_check_threshold: float = TAKE_CHECK_THRESHOLD
    # On by default: it acts only where a label is empty for the whole take (a reduced set),
    # never on a full-set take.
    absent_check: bool = True
    # On by default by a rule fixed before its results (README, "Empty labels filled"): validation
    # production body F1 +0.15, studio-placed, grab and reduced-set takes and the real ones not lower.
    empty_fill: bool = True
    # On by default by a rule fixed before its confirmation runs (docs/rules/2026-12-25_segment_swaps.txt):
    # new production, grab, cmu41, pig seeds and the real takes: 2 takes changed, both right, none worse.
    segment_check: bool = True

    def check(self):
        if self.th_pos <= 0:
            raise RomoError(f"th_pos must be positive metres, got {self.th_pos}")
        if self.lambda_fet < 0 or self.th_fet < 0:
            raise RomoError("lambda_fet and th_fet must not be negative")
        if self.q < 0:
            raise RomoError(f"q must be >= 0, got {self.q}")
        if self.window < 1:
            raise RomoError(f"window must be at least 1 frame, got {self.window}")
        if self.split_run < 0 or self.candidates < 1:
            raise RomoError("split_run must be >= 0 and candidates >= 1")
        self.rigid_params().check()
        if not 0.0 < self.take_check_threshold <= 1.0:
            raise RomoError(f"take_check_threshold must be in (0, 1], got {self.take_check_threshold}")

    def rigid_params(self) -> RigidParams:
        return RigidParams(release=self.rigid_release, accept=self.rigid_accept)

    def frames(self, count: int, frame_rate: float) -> int:
        """A 120 Hz frame count at ``frame_rate`` (at least 1 where count is)."""
        if count <= 0:
            return 0
        return max(1, int(round(count * frame_rate / REFERENCE_RATE)))


# The parameters as CLI flags (field, type, help), for the label and eval commands.
_FLAGS = (("lambda_fet", float, "feature weight in the edge weight, metres"),
          ("th_pos", float, "largest step between frames, metres per 120 Hz frame"),
          ("th_fet", float, "largest feature cosine distance of an edge (0-2)"),
          ("q", float, "L-q norm of tracklet confidences: 0 votes, 1 sums"),
          ("window", int, "largest frame gap bridged, in 120 Hz frames"),
          ("split_run", int, "120 Hz frames a new label must hold to split a tracklet (0 never)"),
          ("rigid_release", float, "rigid check: median miss (m) that releases a label"),
          ("rigid_accept", float, "rigid check: largest miss (m) at which a point takes a free label"),
          ("take_check_threshold", float, "take check: disagreement with the layout's anatomy (0-1) "
                                          "that swaps two labels for the whole take"))


def add_tracklet_arguments(parser) -> None:
    """Add ``--lambda-fet``, ``--th-pos``, ... and ``--motion``; a flag left out takes the
    layout's default (models/<layout>_tracklets.json, else TrackletParams')."""
    defaults = TrackletParams()
    for name, kind, text in _FLAGS:
        parser.add_argument("--" + name.replace("_", "-"), type=kind, default=None,
                            help=f"{text} (default: the layout's, else {getattr(defaults, name)})")
    parser.add_argument("--motion", action=argparse.BooleanOptionalAction, default=None,
                        help="link adjacent frames against constant-velocity predictions "
                             "(default: the layout's, else on)")
    parser.add_argument("--rigid", action=argparse.BooleanOptionalAction, default=None,
                        help="check labels against the take's rigid marker pairs "
                             "(default: the layout's, else on)")
    parser.add_argument("--take-check", action=argparse.BooleanOptionalAction, default=None,
                        help="swap labels that contradict the layout's anatomy for the whole take "
                             "(default: the layout's, else off)")
    parser.add_argument("--absent-check", action=argparse.BooleanOptionalAction, default=None,
                        help="give a label no point carries for the whole take to the neighbouring "
                             "label's points that fit it better (default: the layout's, else on)")
    parser.add_argument("--segment-check", action=argparse.BooleanOptionalAction, default=None,
                        help="exchange two neighbours on adjacent segments whose labels each move with the "
                             "other's segment for the whole take (default: the layout's, else on)")
    parser.add_argument("--empty-fill", action=argparse.BooleanOptionalAction, default=None,
                        help="give an unlabelled trajectory that keeps an empty body label's distances "
                             "to its segment partners that label (default: the layout's, else on)")


def tracklet_params_from_args(args, base: Optional[TrackletParams] = None) -> TrackletParams:
    """TrackletParams from arguments added by ``add_tracklet_arguments`` over ``base``
    (the layout's defaults; TrackletParams() without), checked."""
    given = {name: getattr(args, name) for name, _, _ in _FLAGS if getattr(args, name) is not None}
    base = base or TrackletParams()
    for flag in ("motion", "rigid", "take_check", "absent_check", "empty_fill", "segment_check"):
        if getattr(args, flag) is not None:
            given[flag] = bool(getattr(args, flag))
    params = replace(base, **given)
    params.check()
    return params


@dataclass
class Tracklets:
    """A take's tracklets over its flattened visible samples (``tracklet_graph.Nodes``)."""

    nodes: object  # tracklet_graph.Nodes
    order: np.ndarray  # int64 [n]: nodes tracklet by tracklet, in time order
    starts: np.ndarray  # int64 [K+1]: tracklet k is order[starts[k]:starts[k+1]]

    @property
    def count(self) -> int:
        return len(self.starts) - 1

    def ids(self) -> np.ndarray:
        """int32 [T, P]: tracklet id of each sample, -1 where absent."""
        out = np.full(self.nodes.n_frames * self.nodes.n_points, -1, np.int32)
        out[self.nodes.flat[self.order]] = np.repeat(np.arange(self.count, dtype=np.int32),
                                                     np.diff(self.starts))
        return out.reshape(self.nodes.n_frames, self.nodes.n_points)


def _check_inputs(positions, features, confidences):
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise RomoError(f"positions must be [frames, points, 3], got {positions.shape}")
    T, P = positions.shape[:2]
    if features is not None and (features.ndim != 3 or features.shape[:2] != (T, P)):
        raise RomoError(f"features must be [{T}, {P}, F], got {features.shape}")
    if confidences is not None and (confidences.ndim != 3 or confidences.shape[:2] != (T, P)
                                    or confidences.shape[2] < 2):
        raise RomoError(f"confidences must be [{T}, {P}, labels + 1], got {confidences.shape}")


def build_tracklets(positions: np.ndarray, features: Optional[np.ndarray], frame_rate: float,
                    params: Optional[TrackletParams] = None,
                    labels: Optional[np.ndarray] = None, nodes: Optional[Nodes] = None) -> Tracklets:
    """Greedy K-partite clustering of a take's points into tracklets. ``labels`` int [T, P]
    (per-frame labels, -1 none) give ``params.motion`` its velocities where they can.
    ``nodes``: the positions' ``flatten_nodes``, when the caller has them."""
    params = params or TrackletParams()
    params.check()
    positions = np.asarray(positions, dtype=np.float32)
    _check_inputs(positions, features, None)
    if not np.isfinite(frame_rate) or frame_rate <= 0:
        raise RomoError(f"frame rate must be positive, got {frame_rate}")
    nodes = flatten_nodes(positions) if nodes is None else nodes
    use_features = features is not None and params.lambda_fet > 0
    cosine = FeatureCosine(np.asarray(features)) if use_features else None
    node_labels = None if labels is None else np.asarray(labels).reshape(-1)[nodes.flat]
    _, pred = link_chains(nodes, frame_rate, params.th_pos, params.lambda_fet, params.th_fet,
                          params.frames(params.window, frame_rate), cosine, params.motion, node_labels)
    _, order, starts = chain_ids(pred)
    return Tracklets(nodes, order, starts)


def fixes_array(fixes: Fixes, shape: Tuple[int, int], n_labels: int) -> np.ndarray:
    """Fixes as int32 [T, P]: a label in 0..N-1, -1 = null, FIX_NONE = not fixed."""
    out = np.full(shape, FIX_NONE, np.int32)
    if fixes is None:
        return out
    if isinstance(fixes, Mapping):
        for (t, p), lab in fixes.items():
            if not (0 <= int(t) < shape[0] and 0 <= int(p) < shape[1]):
                raise RomoError(f"fix at frame {t}, point {p} is outside the take {shape}")
            out[int(t), int(p)] = int(lab)
    else:
        arr = np.asarray(fixes)
        if arr.shape != shape:
            raise RomoError(f"fixes must be [{shape[0]}, {shape[1]}], got {arr.shape}")
        out[...] = arr
    bad = (out != FIX_NONE) & ((out < -1) | (out >= n_labels))
    if bad.any():
        raise RomoError(f"fixed labels must be -1 (null) or 0..{n_labels - 1}")
    return out


def per_frame_labels(positions, conf_rows, fixes=None, node_label=None, nodes=None) -> np.ndarray:
    """int32 [T, P] per-frame labels for the motion pass's velocities: the user's fixes
    (``fixes_array`` flattened) where given, else the confidences' argmax (``node_label``
    and ``nodes``, the positions' ``flatten_nodes``, when the caller has them); -1 null or absent."""
    T, P = positions.shape[:2]
    nodes = flatten_nodes(positions) if nodes is None else nodes
    null = conf_rows.shape[1] - 1
    lab = node_argmax(conf_rows, nodes.flat) if node_label is None else node_label
    if fixes is not None:
        fixed = fixes[nodes.flat]
        lab = np.where(fixed != FIX_NONE, fixed, lab)
    out = np.full(T * P, -1, np.int32)
    out[nodes.flat] = np.where(lab == null, -1, lab)
    return out.reshape(T, P)


def _rigid_check(positions, labels, conf, n_labels, params, fixes):
    """Labels and confidences (flat) after ``rigid_relabel``; a label it gave has
    confidence 1 - cost / (2 * accept): 0.5 at the largest cost it takes (and where a
    later pass handed a label back)."""
    T, P = positions.shape[:2]
    new, changed, cost = rigid_relabel(positions, labels.reshape(T, P), n_labels,
                                       params.rigid_params(), locked=(fixes != FIX_NONE).reshape(T, P))
    new, changed, cost = new.ravel(), changed.ravel(), cost.ravel()
    conf = conf.copy()
    moved = changed & (new >= 0)
    conf[moved] = np.nan_to_num(1.0 - cost[moved] / (2.0 * params.rigid_accept), nan=0.5)
    return new, conf


def label_tracklets(positions: np.ndarray, features: Optional[np.ndarray],
                    confidences: np.ndarray, frame_rate: float,
                    params: Optional[TrackletParams] = None, fixes: Fixes = None,
                    tracklets: Optional[Tracklets] = None, joinable: Optional[np.ndarray] = None
                    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Label a take through its tracklets.

    ``fixes``: user-fixed labels that are honoured and spread to their
    tracklets, as {(frame, slot): label} or an int [T, P] array (label 0..N-1,
    -1 = null, FIX_NONE = not fixed); fixes at absent samples are ignored. A
    tracklet holding different fixes is cut between them, where the per-frame
    labels agree best with the two fixes. ``tracklets`` reuses an earlier
    ``build_tracklets`` result (same positions, features and params). ``joinable``: bool
    [N], the labels whose minor tracklets may join a steady label's path (rare_labels.py;
    the layout's body markers: finger markers a centimetre apart continue each other's
    paths by chance); None: all.

    Returns labels int32 [T, P] (0..N-1, -1 null or absent), tracklet ids
    int32 [T, P] (-1 absent) and tracklet_conf float32 [T, P]: the tracklet's
    normalised score for the sample's label (vote share for q = 0, power mean
    of the confidences otherwise; 1 at fixed samples; NaN where absent).
    """
    params = params or TrackletParams()
    params.check()
    positions = np.asarray(positions, dtype=np.float32)
    # an array, or rows kept sparsely (labelling.top_scores.TopScores: read through its take)
    confidences = confidences if hasattr(confidences, "take") else np.asarray(confidences)
    _check_inputs(positions, features, confidences)
    T, P = positions.shape[:2]
    L = confidences.shape[2]
    null = L - 1
    conf_rows = confidences.reshape(T * P, L)
    fixes = fixes_array(fixes, (T, P), null).ravel()
    # nodes are the visible samples in (frame, slot) order, whoever built the tracklets
    nodes = flatten_nodes(positions) if tracklets is None else tracklets.nodes
    node_label = node_argmax(conf_rows, nodes.flat)
    if tracklets is None:
        motion_labels = per_frame_labels(positions, conf_rows, fixes, node_label, nodes) if params.motion else None
        tracklets = build_tracklets(positions, features, frame_rate, params, motion_labels, nodes)
    nodes = tracklets.nodes
    order = tracklets.order
    flat = nodes.flat[order]
    seq = node_label[order]
    fixed = fixes[flat]

    starts = tracklets.starts
    starts = apply_cuts(starts, split_cuts(seq, starts, params.frames(params.split_run, frame_rate), null))
    fixed_seq = np.where(fixed < 0, np.where(fixed == -1, null, FIX_NONE), fixed)
    starts = apply_cuts(starts, fix_cuts(fixed_seq, seq, starts))

    K = len(starts) - 1
    trk = np.repeat(np.arange(K, dtype=np.int32), np.diff(starts))
    node_trk = np.empty_like(trk)
    node_trk[order] = trk
    scores = tracklet_scores(conf_rows, nodes.flat, node_trk, node_label, K, params.q)
    if not np.isfinite(scores).all():
        raise RomoError("confidences must be finite wherever a point is present")
    forced = np.full(K, FIX_NONE, np.int32)
    has = fixed != FIX_NONE
    forced[trk[has]] = fixed[has]  # one distinct fix per tracklet after the cuts
    frame = nodes.frame[order]
    lab = resolve_conflicts(frame, trk, scores, forced, fixed, T, params.candidates)

    conf = normalised_scores(scores, starts, params.q)[trk, lab].astype(np.float32)
    conf[has] = 1.0
    labels = np.full(T * P, -1, np.int32)
    labels[flat] = np.where(lab == null, -1, lab)
    out_conf = np.full(T * P, np.nan, np.float32)
    out_conf[flat] = conf
    ids = np.full(T * P, -1, np.int32)
    ids[flat] = trk
    if params.rigid:
        # a minor label's tracklet that runs on into a steady label's path first (rare_labels.py)
        labels = rare_labels.join_minor_tracklets(positions, labels.reshape(T, P), ids.reshape(T, P), null,
                                                  rare_labels.MINOR_SHARE, joinable=joinable,
                                                  locked=(fixes != FIX_NONE).reshape(T, P))[0].ravel()
        labels, out_conf = _rigid_check(positions, labels, out_conf, null, params, fixes)
    return labels.reshape(T, P), ids.reshape(T, P), out_conf.reshape(T, P)
