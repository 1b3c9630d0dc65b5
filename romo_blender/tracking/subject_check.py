"""Labels checked against a calibrated subject (issue 19, step 4: labelling with a subject).

With a subject file the solve knows where each marker sits on this performer, so a solve of
the labelled take re-creates every marker to a few millimetres. Two label errors then show
plainly, where the layout's generic geometry (the rigid check, the networks) left them open:
a point the labeller left null while its marker's label is empty in that frame (the fingers:
a null costs the fill, not just a label), and a sample labelled as a neighbour (finger and
elbow swaps), centimetres off its label's re-created place.

The pass, per frame, over the labelled result and one subject solve of it:
1. each marker's threshold is ``release`` or ``release_scale`` x the median distance of its
   labelled samples from their re-created places over the take, whichever is larger (a real
   take's soft tissue and the subject's fit leave its markers further off than a synthetic
   one's: the scale keeps the check to what is off for *this* marker);
2. a labelled sample further than its threshold is released: point and label open;
3. open points (released and null ones) and open labels (released and empty ones) of a
   frame are matched greedily by the distance to the label's re-created place, where it is
   under the label's threshold; a released sample left unmatched gets its label back where
   that is still free (the solve's outlier passes still leave it out). Locked samples (user
   fixes) are never released or moved.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..errors import RomoError
from .rigid_check import match_open, open_pairs, taken_labels

_CHUNK = 4096  # frames per block of candidate distances


@dataclass
class SubjectCheckParams:
    release: float = 0.01  # m: the least distance from the re-created place that releases a sample
    release_scale: float = 4.0  # x a marker's median distance: its threshold where that is larger

    def check(self):
        if not (np.isfinite(self.release) and self.release > 0):
            raise RomoError(f"subject check: release must be a positive distance in metres, got {self.release!r}")
        if not (np.isfinite(self.release_scale) and self.release_scale >= 0):
            raise RomoError(f"subject check: release_scale must be >= 0, got {self.release_scale!r}")


def marker_thresholds(dist: np.ndarray, labels: np.ndarray, n_labels: int, params: SubjectCheckParams) -> np.ndarray:
    """[n_labels] each label's threshold (m) from its samples' distances (see the module text)."""
    t, p = np.nonzero((labels >= 0) & np.isfinite(dist))
    lab, d = labels[t, p], dist[t, p]
    med = np.full(n_labels, 0.0)
    order = np.argsort(lab, kind="stable")
    lab, d = lab[order], d[order]
    starts = np.searchsorted(lab, np.arange(n_labels + 1))
    for m in np.flatnonzero(np.diff(starts)):
        med[m] = np.median(d[starts[m]:starts[m + 1]])
    return np.maximum(params.release, params.release_scale * med)


def subject_relabel(positions: np.ndarray, labels: np.ndarray, predicted: np.ndarray,
                    params: Optional[SubjectCheckParams] = None, locked: Optional[np.ndarray] = None
                    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels corrected against the subject's re-created markers (see the module text).

    positions float [T, P, 3] (NaN absent), labels int [T, P] (-1 null), predicted float
    [T, N, 3] each label's re-created place (NaN where the solve has none), ``locked`` bool
    [T, P]: samples never changed. Returns new labels int32 [T, P], a bool [T, P] of the
    samples whose label changed, and their confidence [T, P] (NaN where unchanged), as the
    rigid check gives its own: 1 - distance / (2 x the label's threshold), 0.5 at the
    threshold."""
    params = params or SubjectCheckParams()
    params.check()
    pos = np.asarray(positions, np.float32)
    pred = np.asarray(predicted, np.float32)
    lab = np.asarray(labels).astype(np.int32, copy=True)
    T, P = lab.shape
    N = pred.shape[1]
    if pred.shape[0] != T or pos.shape[:2] != (T, P):
        raise RomoError(f"subject check: {T} frames of labels, {pos.shape[0]} of points, {pred.shape[0]} re-created")
    vis = np.isfinite(pos).all(2)
    lab[~vis] = -1
    locked = np.zeros((T, P), bool) if locked is None else np.asarray(locked, bool) & vis
    t_l, p_l = np.nonzero(lab >= 0)
    l_l = lab[t_l, p_l]
    dist = np.full((T, P), np.nan, np.float32)
    dist[t_l, p_l] = np.linalg.norm(pos[t_l, p_l] - pred[t_l, l_l], axis=1)
    th = marker_thresholds(dist, lab, N, params).astype(np.float32)
    bad = (dist[t_l, p_l] > th[l_l]) & ~locked[t_l, p_l]  # NaN (no re-created place): kept
    held = np.zeros((T, N), bool)
    held[t_l[~bad], l_l[~bad]] = True
    label_open = ~held & np.isfinite(pred[..., 0])
    point_open = vis & ~locked & (lab < 0)
    point_open[t_l[bad], p_l[bad]] = True
    cand = []
    for s in range(0, T, _CHUNK):
        tt, pp, ll = open_pairs(point_open, label_open, s, min(T, s + _CHUNK))
        c = np.linalg.norm(pos[tt, pp] - pred[tt, ll], axis=1)
        ok = c < th[ll]
        cand.append((tt[ok], pp[ok], ll[ok].astype(np.int32), c[ok]))
    new = lab.copy()
    new[t_l[bad], p_l[bad]] = -1
    ct, cp, cl, cc = (np.concatenate(v) for v in zip(*cand)) if cand else (np.zeros(0, np.int64),) * 4
    won = match_open(ct, cp, cl, cc, P, N)
    new[ct[won], cp[won]] = cl[won]
    conf = np.full((T, P), np.nan, np.float32)
    conf[ct[won], cp[won]] = 1.0 - cc[won] / (2.0 * th[cl[won]])
    # a released sample nothing claimed keeps its label where that is still free
    tr, pr, lr = t_l[bad], p_l[bad], l_l[bad]
    back = (new[tr, pr] < 0) & ~taken_labels(new, T, N)[tr, lr]
    new[tr[back], pr[back]] = lr[back]
    changed = new != lab
    return new, changed, np.where(changed, conf, np.nan)
