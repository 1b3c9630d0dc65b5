"""Whole-take label swaps, found against the layout's anatomy rather than the take's labels.

The rigid check (rigid_check.py) learns its marker pairs from the take's own labels, so a
label that is wrong for the whole take (a thigh marker placed low and labelled as the
knee, one left/right pair exchanged) teaches it the wrong partners and stays. This check
trusts only the layout: in the template subject (the layout's offsets on the reference
skeleton) every marker is nearer some markers than its swap partner is. For a candidate
pair A, B (neighbours on the body, or left/right counterparts) each reference marker x
votes whether the take agrees: is x nearer A than B, as in the template? Votes are the
template's distance difference (capped), only where it is clear (> ``margin``), and
count less the further x sits from A and B in the skeleton (limbs far away move about).
An ordering of distances survives what real labs change (a marker higher on the thigh,
wider waist markers, another subject's size), which a template distance does not. A
pair whose agreement is below -``threshold`` is swapped for the whole take, the most
contradicted first, and the votes are taken again.

Measured with true labels and one injected swap per take (thigh/knee, shin/ankle, the
two wrist markers, front/back waist, upper arm/elbow and every left/right pair of one
marker; 28 pairs, cmu41): see the README's take-level check paragraph. Only body markers
take part (pairs and votes). The two wrist
markers are not found: they are the ends of one bar, 6 cm apart, and nothing but the
side the thumb is on tells them apart, which distances do not show.
"""

from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from ..body.skeleton import PARENTS
from ..body.subject import reference_subject

# Chosen on validation data only (synthetic seeds 2000-2002 and the five shared real
# cmu41 takes, each with every injected swap): restored 75 / 84 and 127 / 140, no clean
# take changed; threshold 0.3 changed clean takes, 0.5 restored fewer.
THRESHOLD = 0.4
MARGIN_M = 0.06  # template distance differences smaller than this do not vote
CAP_M = 0.2  # nor does one vote count for more than this
HOP_WEIGHT = 2.0  # a vote counts 1 / (1 + HOP_WEIGHT * joints between x and the pair)
NEIGHBOUR_M = 0.35  # candidate pairs: markers this near in the template, or counterparts
MIN_VOTES = 5
SAMPLE_FRAMES = 600  # median distances from this many evenly spaced frames
MAX_SWAPS = 8


@dataclass
class TakeSwap:
    """Two labels exchanged for the whole take (names of the layout's markers)."""

    a: str
    b: str
    agreement: float  # of the take with the template before the swap, -1..1
    votes: int
    # "swap"; "absent": b's points given to a, which no point carried (absent_labels.py),
    # agreement then the fit gained
    kind: str = "swap"

    def message(self) -> str:
        if self.kind == "absent":
            return f"{self.b}'s points fit {self.a}, which no point carried: relabelled {self.a}"
        return f"{self.a} and {self.b} look swapped for the whole take: swapped"


@dataclass
class TakeTemplate:
    names: List[str]
    distances: np.ndarray  # [M, M] template marker distances, metres
    hops: np.ndarray  # [M, M] joints between the markers' segments
    pairs: List[tuple]  # candidate (a, b)
    voters: np.ndarray  # bool [M]: markers whose distances vote (the body's)


def _joint_hops(n_joints: int) -> np.ndarray:
    adj = [[] for _ in range(n_joints)]
    for j, p in enumerate(PARENTS):
        if p >= 0:
            adj[j].append(p)
            adj[p].append(j)
    hops = np.full((n_joints, n_joints), n_joints, np.int64)
    for s in range(n_joints):
        hops[s, s] = 0
        queue = [s]
        while queue:
            u = queue.pop(0)
            for v in adj[u]:
                if hops[s, v] > hops[s, u] + 1:
                    hops[s, v] = hops[s, u] + 1
                    queue.append(v)
    return hops


def _counterparts(a: str, b: str) -> bool:
    return len(a) > 1 and a[1:] == b[1:] and {a[0], b[0]} == {"L", "R"}


def take_template(layout) -> TakeTemplate:
    """The layout's markers on its reference subject, standing in the rest pose."""
    subject = reference_subject(layout)
    rest = subject.skeleton.rest_positions()
    joints = np.asarray(layout.joints)
    X = rest[joints] + subject.marker_offsets
    D = np.linalg.norm(X[:, None] - X[None], axis=-1)
    hops = _joint_hops(len(PARENTS))[np.ix_(joints, joints)]
    names = list(layout.names)
    # Body markers only: fingers bend through their whole range in a take, so no distance
    # ordering of hand markers holds (with them, production hand F1 fell 99.82 -> 98.84).
    body = np.array([p == "body" for p in layout.parts])
    pairs = [(a, b) for a in range(len(names)) for b in range(a + 1, len(names))
             if body[a] and body[b] and (D[a, b] < NEIGHBOUR_M or _counterparts(names[a], names[b]))]
    return TakeTemplate(names, D, hops, pairs, body)


_TEMPLATES = {}  # (layout name, marker names) -> TakeTemplate: the reference subject is built once


def template_for(layout) -> TakeTemplate:
    """``take_template(layout)``, built once per layout."""
    key = (layout.name, tuple(layout.names))
    if key not in _TEMPLATES:
        _TEMPLATES[key] = take_template(layout)
    return _TEMPLATES[key]


def _median_distances(positions, labels, n_markers) -> np.ndarray:
    """[M, M] median distance between the points of two labels over sampled frames."""
    T = positions.shape[0]
    rows = np.unique(np.linspace(0, T - 1, min(T, SAMPLE_FRAMES)).astype(int))
    Y = np.full((len(rows), n_markers, 3), np.nan, np.float32)
    lab = labels[rows]
    r, c = np.nonzero((lab >= 0) & (lab < n_markers))
    Y[r, lab[r, c]] = positions[rows][r, c]
    i, j = np.triu_indices(n_markers, 1)  # each pair once: the matrix is symmetric
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(Y[:, i] - Y[:, j], axis=-1).T  # [pairs, frames], contiguous per pair
    med = np.full((n_markers, n_markers), np.nan, np.float32)
    med[i, j] = med[j, i] = nanmedian_rows(d)
    np.fill_diagonal(med, 0.0)
    return med


def nanmedian_rows(d: np.ndarray) -> np.ndarray:
    """np.nanmedian over each row by one sort (NaN sorts last), without its all-NaN warnings."""
    n = np.isfinite(d).sum(1)
    s = np.sort(d, axis=1)
    if s.shape[1] == 0:
        return np.full(len(d), np.nan, np.float32)
    lo = np.take_along_axis(s, np.maximum((n - 1) // 2, 0)[:, None], 1)[:, 0]
    hi = np.take_along_axis(s, np.minimum(n // 2, s.shape[1] - 1)[:, None], 1)[:, 0]
    return np.where(n > 0, (lo + hi) / 2, np.nan)


def agreement(median: np.ndarray, template: TakeTemplate, a: int, b: int):
    """(agreement -1..1, votes) of the take's distance ordering with the template's for
    labels a and b; agreement None with fewer than MIN_VOTES votes."""
    g, n = agreements(median, template, np.array([a]), np.array([b]))
    return (None if np.isnan(g[0]) else float(g[0])), int(n[0])


def agreements(median, template: TakeTemplate, a: np.ndarray, b: np.ndarray):
    """``agreement`` of many pairs at once: (agreement [K], NaN under MIN_VOTES; votes [K])."""
    dt = template.distances[a] - template.distances[b]  # [K, M]; > 0: x is nearer b in the template
    do = median[a] - median[b]
    ok = (np.abs(dt) > MARGIN_M) & np.isfinite(do) & template.voters[None]
    k = np.arange(len(a))
    ok[k, a] = False
    ok[k, b] = False
    hops = np.minimum(template.hops[a], template.hops[b])
    w = np.where(ok, np.minimum(np.abs(dt), CAP_M) / (1.0 + HOP_WEIGHT * hops), 0.0)
    votes = ok.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.sum(w * np.sign(dt) * np.sign(np.nan_to_num(do)), 1) / w.sum(1)
    return np.where(votes >= MIN_VOTES, g, np.nan), votes


def template_fit(d: np.ndarray, template: TakeTemplate, as_label: int) -> float:
    """Mean |log ratio| of one label's points' median distances ``d`` [M] (NaN absent) to
    the template subject's distances from ``as_label``, the take's size factored out (the
    median ratio), over the body labels present; inf with none."""
    ok = template.voters & np.isfinite(d) & (d > 0) & (template.distances[as_label] > 0)
    if not ok.any():
        return float("inf")
    r = np.log(d[ok] / template.distances[as_label, ok])
    return float(np.mean(np.abs(r - np.median(r))))


def _contradiction(g: np.ndarray) -> float:
    """How much the take contradicts the template over all candidate pairs."""
    return float(np.nansum(np.maximum(-g, 0.0)))


def find_take_swaps(positions, labels, template: TakeTemplate, threshold: float = THRESHOLD,
                    locked: Optional[np.ndarray] = None):
    """(permutation [M]: label a's points are those labelled perm[a], swaps made).

    positions [T, P, 3] NaN absent; labels [T, P] layout index, -1 none. ``locked``: bool
    [M], labels the artist fixed somewhere in the take, never swapped. Of the pairs
    contradicted by more than ``threshold``, the swap made is the one that lowers the
    take's contradiction over all candidate pairs the most (a left/right ankle swap also
    contradicts ankle/heel, whose swap would leave the rest wrong)."""
    M = len(template.names)
    median = _median_distances(np.asarray(positions, np.float32), np.asarray(labels), M)
    perm = np.arange(M)
    swaps = []
    if not template.pairs:
        return perm, swaps
    A = np.array([a for a, _ in template.pairs])
    B = np.array([b for _, b in template.pairs])
    movable = np.ones(len(A), bool) if locked is None else ~(locked[A] | locked[B])
    done = np.zeros(len(A), bool)
    for _ in range(MAX_SWAPS):
        med = median[np.ix_(perm, perm)]
        g, votes = agreements(med, template, A, B)
        now = _contradiction(g)
        best = None
        for k in np.flatnonzero((g < -threshold) & movable & ~done):
            trial = perm.copy()
            trial[A[k]], trial[B[k]] = trial[B[k]], trial[A[k]]
            after = _contradiction(agreements(median[np.ix_(trial, trial)], template, A, B)[0])
            if after < now and (best is None or after < best[0]):
                best = (after, k)
        if best is None:
            break
        k = best[1]
        a, b = A[k], B[k]
        perm[a], perm[b] = perm[b], perm[a]
        done[k] = True
        swaps.append(TakeSwap(template.names[a], template.names[b], round(float(g[k]), 3), int(votes[k])))
    return perm, swaps


def apply_permutation(labels: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """Labels with each label a given to the points that held perm[a]."""
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    labels = np.asarray(labels)
    out = labels.copy()
    known = (labels >= 0) & (labels < len(perm))
    out[known] = inverse[labels[known]]
    return out
