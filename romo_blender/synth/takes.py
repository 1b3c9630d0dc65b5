"""Synthetic captures: a tracker-like noise model on posed subjects (body.subject), and two
outputs, a whole take (``generate_take``, for the ``synth`` command) and a fast batch of
independent frames (``sample_frames``, for training code).

Noise presets (``NOISE_PRESETS``; ``noise_config(name)`` returns an editable copy):

* ``clean``: no occlusion, ghosts, swaps or jitter.
* ``production``: occlusion 0.5 % of body and 6 % of hand samples, heavy-tailed gaps
  (60 % of body and 80 % of hand gaps last 10 frames or less, the rest log-uniform up to
  200 frames), rare flickering ghosts near the body plus 0-2 persistent ghost trajectories
  (a prop reflection riding a hand, or a static reflection), label swaps between close
  markers (mostly fingers), 0.4 mm measurement noise and the shift model of LocalMoCap
  (a marker's per-frame shift probability |N(0, sigma)| capped at 2 sigma, shift uniform
  in +-beta).
* ``grab``: 15 % overall occlusion (body 10 %, hands 29 %, in proportion to the real
  data), more ghosts and swaps.
* ``jitter-0.2``, ``jitter-0.5``, ``jitter-1.0``: only uniform jitter of +-0.2/0.5/1.0 cm
  on every coordinate of every sample (the solver's jitter-robustness sweep).

Every preset also turns the take about the vertical axis by a random angle and moves it
across the capture volume (``rotate``/``translate``).
"""

import copy
import heapq
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..body.layouts import PARTS, Layout, load_layout
from ..body.rotations import matrix_to_rotvec, rotvec_to_matrix, yaw_matrix
from ..body.skeleton import JOINT_NAMES, PARENTS, attach, bone_axes, forward_kinematics, make_skeleton, twist_angles
from ..body.subject import Subject, sample_subject
from ..errors import RomoError
from ..io.capture import Capture
from .motion import Motion, procedural_motion


@dataclass
class NoiseConfig:
    occlusion: Dict[str, float] = field(default_factory=lambda: {p: 0.0 for p in PARTS})
    short_gap_fraction: Dict[str, float] = field(default_factory=lambda: {"body": 0.6, "left_hand": 0.8,
                                                                          "right_hand": 0.8})
    max_gap: int = 200
    frame_ghosts: Tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)  # P(0..3 ghosts) per part per frame (batches)
    ghost_events_per_s: float = 0.0  # flickering ghosts per part per second (takes)
    persistent_ghosts: Tuple[int, int] = (0, 0)  # min, max persistent ghost trajectories per take
    swaps_per_min: Dict[str, float] = field(default_factory=lambda: {p: 0.0 for p in PARTS})
    measurement_sd: float = 0.0  # metres, Gaussian on every coordinate
    shift_sigma: float = 0.0  # shift model: per-marker probability |N(0, sigma)| capped at 2 sigma
    shift_beta: Dict[str, float] = field(default_factory=lambda: {"body": 0.02, "left_hand": 0.01,
                                                                  "right_hand": 0.01})
    uniform_jitter: float = 0.0  # metres: uniform in +-value on every coordinate
    rotate: bool = True  # random rotation about the vertical
    translate: float = 1.5  # random translation in +-value metres (x and y)
    name: str = "custom"


def _preset(name, **kw):
    cfg = NoiseConfig(name=name)
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


NOISE_PRESETS = {
    "clean": _preset("clean"),
    "production": _preset(
        "production", occlusion={"body": 0.005, "left_hand": 0.06, "right_hand": 0.06},
        frame_ghosts=(0.85, 0.1, 0.04, 0.01), ghost_events_per_s=0.5, persistent_ghosts=(0, 2),
        swaps_per_min={"body": 0.2, "left_hand": 1.0, "right_hand": 1.0}, measurement_sd=0.0004,
        shift_sigma=0.002),
    "grab": _preset(
        "grab", occlusion={"body": 0.10, "left_hand": 0.29, "right_hand": 0.29},
        frame_ghosts=(0.6, 0.25, 0.1, 0.05), ghost_events_per_s=2.0, persistent_ghosts=(0, 3),
        swaps_per_min={"body": 0.5, "left_hand": 3.0, "right_hand": 3.0}, measurement_sd=0.0006,
        shift_sigma=0.005),
}
for _cm in ("0.2", "0.5", "1.0"):
    NOISE_PRESETS[f"jitter-{_cm}"] = _preset(f"jitter-{_cm}", uniform_jitter=float(_cm) / 100.0)


def noise_config(noise="production") -> NoiseConfig:
    """A copy of a preset by name (see NOISE_PRESETS), or the given NoiseConfig."""
    if isinstance(noise, NoiseConfig):
        return noise
    if noise not in NOISE_PRESETS:
        raise RomoError(f"unknown noise preset {noise!r} (one of {', '.join(NOISE_PRESETS)})")
    return copy.deepcopy(NOISE_PRESETS[noise])


def _rate(cfg_map, layout):
    return np.array([cfg_map.get(p, 0.0) for p in layout.parts])


def gap_lengths(n: int, short_fraction: float, rng: np.random.Generator, max_gap: int = 200) -> np.ndarray:
    """Heavy-tailed gap lengths: ``short_fraction`` geometric on 1-10, the rest log-uniform 11-max."""
    short = rng.random(n) < short_fraction
    g = np.minimum(rng.geometric(0.3, n), 10)
    long = np.exp(rng.uniform(np.log(11), np.log(max_gap + 1), n)).astype(np.int64)
    return np.where(short, g, np.minimum(long, max_gap))


def _mean_gap(short_fraction, max_gap=200):
    p = 0.3
    k = np.arange(1, 11)
    pk = p * (1 - p) ** (k - 1)
    pk[-1] += 1 - pk.sum()
    short = (k * pk).sum()
    long = (max_gap + 1 - 11) / np.log((max_gap + 1) / 11)
    return short_fraction * short + (1 - short_fraction) * long


def occlusion_mask(layout: Layout, n_frames: int, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """bool [T, M], True = occluded. Per marker an alternating renewal process: visible
    spans are exponential, gaps heavy-tailed (``gap_lengths``), with the visible mean set so
    that the expected missing fraction is the part's rate; gaps never merge, so every gap
    is 1 to ``max_gap`` frames long."""
    occ = np.zeros((n_frames, layout.n_markers), dtype=bool)
    rates = _rate(cfg.occlusion, layout)
    for m in np.flatnonzero(rates > 0):
        f = min(rates[m], 0.95)
        sf = cfg.short_gap_fraction.get(layout.parts[m], 0.7)
        mean_gap = _mean_gap(sf, cfg.max_gap)
        mean_vis = mean_gap * (1 - f) / f
        t = -rng.exponential(mean_vis + mean_gap)  # random phase before frame 0
        while t < n_frames:
            t += rng.exponential(mean_vis)
            g = int(gap_lengths(1, sf, rng, cfg.max_gap)[0])
            s = int(np.ceil(t))
            if s + g > 0 and s < n_frames:
                occ[max(s, 0):s + g, m] = True
            t = s + g + 1  # at least one visible frame between gaps
    return occ


def _shift_noise(layout, n_frames, cfg, rng, dtype=np.float64):
    """Shift model: per marker p = min(|N(0, sigma)|, 2 sigma); shifted frames move by U(+-beta)."""
    T, M = n_frames, layout.n_markers
    out = np.zeros((T, M, 3), dtype=dtype)
    if cfg.shift_sigma > 0:
        p = np.minimum(np.abs(rng.normal(0, cfg.shift_sigma, M)), 2 * cfg.shift_sigma)
        hit = rng.random((T, M), dtype=np.float32) < p
        t, m = np.nonzero(hit)
        beta = _rate(cfg.shift_beta, layout)
        out[t, m] += rng.uniform(-1, 1, (len(t), 3)) * beta[m, None]
    if cfg.measurement_sd > 0:
        out += rng.standard_normal((T, M, 3), dtype=np.float32) * np.float32(cfg.measurement_sd)
    if cfg.uniform_jitter > 0:
        u = rng.random((T, M, 3), dtype=np.float32)
        out += (u * 2 - 1) * np.float32(cfg.uniform_jitter)
    return out


# ---------------------------------------------------------------- posing


def pose_markers(subject: Subject, layout: Layout, local_rot: np.ndarray, root_pos: np.ndarray,
                 offsets: Optional[np.ndarray] = None, marker_offsets: Optional[np.ndarray] = None):
    """FK and markers. Returns (global_rot [T,J,3,3], joints [T,J,3], markers [T,M,3])."""
    off = subject.skeleton.offsets if offsets is None else offsets
    G, P = forward_kinematics(local_rot, off, root_pos)
    mo = subject.marker_offsets if marker_offsets is None else marker_offsets
    return G, P, attach(G, P, layout.joints, mo)


def _global_transform(cfg: NoiseConfig, rng, n=None):
    shape = () if n is None else (n,)
    yaw = rng.uniform(-np.pi, np.pi, shape) if cfg.rotate else np.zeros(shape)
    shift = np.zeros(shape + (3,))
    shift[..., :2] = rng.uniform(-cfg.translate, cfg.translate, shape + (2,))
    return yaw, shift


# ---------------------------------------------------------------- takes


@dataclass
class Take:
    capture: Capture  # unlabelled, as a tracker writes it (*N trajectories)
    truth: Dict[str, np.ndarray]  # see generate_take


def _ghost_tracks(markers, layout, cfg, rng, rate):
    """Ghost trajectories: list of (start frame, positions [L, 3])."""
    T = markers.shape[0]
    tracks = []
    for part in PARTS:
        idx = layout.part_markers(part)
        if len(idx) == 0 or cfg.ghost_events_per_s <= 0:
            continue
        k = rng.poisson(cfg.ghost_events_per_s * T / rate)
        spread = 0.05 if part == "body" else 0.02
        for _ in range(k):
            s = int(rng.integers(0, T))
            L = int(min(rng.geometric(0.2), 40, T - s))
            anchor = markers[s:s + L, rng.choice(idx)]
            pos = anchor + rng.normal(0, spread, 3) + rng.normal(0, 0.001, (L, 3))
            if np.isfinite(pos).all():
                tracks.append((s, pos))
    lo, hi = cfg.persistent_ghosts
    for _ in range(int(rng.integers(lo, hi + 1)) if hi > 0 else 0):
        L = int(rng.integers(T // 5, T + 1))
        s = int(rng.integers(0, T - L + 1))
        if rng.random() < 0.6:  # a prop reflection riding a wrist or hand marker
            cand = [i for i, n in enumerate(layout.names) if any(k in n for k in ("WR", "HAND", "FIN", "MID0"))]
            anchor = markers[s:s + L, rng.choice(cand or list(range(layout.n_markers)))]
            pos = anchor + rng.uniform(-0.15, 0.15, 3)
        else:  # a static reflection somewhere in the volume
            pos = np.broadcast_to(np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 2.5)]), (L, 3))
        pos = pos + rng.normal(0, 0.0005, (L, 3))
        # persistent ghosts flicker too: cut them at a few gaps
        keep = np.ones(L, dtype=bool)
        for g in range(rng.poisson(L / 240.0)):
            a = rng.integers(0, L)
            keep[a:a + rng.integers(1, 30)] = False
        for a, b in true_runs(keep):
            tracks.append((s + a, pos[a:b].copy()))
    return tracks


def true_runs(mask):
    """(start, end) of each run of True in a 1-D bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _swap_streams(markers, layout, cfg, rng, rate):
    """Which marker feeds each stream (a tracker's trajectory chain) at each frame, and the
    frames at which streams are forced to break. A swap exchanges two close markers of one
    part from a frame on without a break; it ends either by swapping back or by a break."""
    T, M = markers.shape[:2]
    src = np.tile(np.arange(M), (T, 1))
    breaks = np.zeros((T, M), dtype=bool)
    swaps = []
    for part in PARTS:
        idx = layout.part_markers(part)
        per_min = cfg.swaps_per_min.get(part, 0.0)
        if len(idx) < 2 or per_min <= 0:
            continue
        limit = 0.10 if part == "body" else 0.04
        for _ in range(rng.poisson(per_min * T / rate / 60.0)):
            t1 = int(rng.integers(1, T - 1))
            a = int(rng.choice(idx))
            d = np.linalg.norm(markers[t1, idx] - markers[t1, a], axis=-1)
            d[idx == a] = np.inf
            if not np.isfinite(d.min()) or d.min() > limit:
                continue
            b = int(idx[np.argmin(d)])
            t2 = min(T, t1 + int(rng.integers(5, 120)))
            sa, sb = np.flatnonzero(src[t1] == a)[0], np.flatnonzero(src[t1] == b)[0]
            src[t1:t2, [sa, sb]] = src[t1:t2, [sb, sa]]
            if t2 < T and rng.random() < 0.5:
                breaks[t2, [sa, sb]] = True
            swaps.append((t1, t2, a, b))
    return src, breaks, swaps


def _pack(tracks, T, pack=True):
    """Assign trajectories (start, end, payload) to columns; with ``pack`` a column holds
    several trajectories separated by at least one missing frame."""
    order = sorted(range(len(tracks)), key=lambda i: tracks[i][0])
    col_of = np.zeros(len(tracks), dtype=np.int64)
    if not pack:
        col_of[order] = np.arange(len(tracks))
        return col_of, len(tracks)
    free: List[Tuple[int, int]] = []  # (end frame, column)
    n_cols = 0
    for i in order:
        s, e = tracks[i][0], tracks[i][1]
        if free and free[0][0] < s:  # the column's last trajectory ended before s - 1
            _, c = heapq.heappop(free)
        else:
            c, n_cols = n_cols, n_cols + 1
        col_of[i] = c
        heapq.heappush(free, (e, c))
    return col_of, n_cols


def seed_subject(layout, seed: int) -> Subject:
    """The subject ``generate_take(seed=seed)`` draws first: the performer of a session whose
    other takes pass it as ``subject=`` (their motions come from their own seeds)."""
    return sample_subject(load_layout(layout), np.random.default_rng(seed))


def generate_take(layout="production", n_frames: int = 1200, seed: int = 0, noise="production",
                  rate: float = 120.0, motion: Optional[Motion] = None, subject: Optional[Subject] = None,
                  pack: bool = True, hands: bool = True, weights: Optional[dict] = None) -> Take:
    """A synthetic take: procedural (or given) motion on a random subject, with the noise
    model applied as a tracker would see it.

    The capture's columns are unlabelled trajectories ``*0..*K-1``: a trajectory ends at a
    gap, at the end of a swap (half the time) or at a ghost's end; with ``pack`` (default) a
    column may hold several trajectories one after the other, always separated by at least
    one missing frame. ``weights``: activity weights for the procedural motion (e.g.
    ``motion.acro_weights(0.2)`` for acrobatics). ``truth`` holds (T frames, C columns,
    M markers, J = 52 joints):

    - ``point_marker`` int16 [T, C]: layout index of the marker each sample came from,
      -1 for a ghost, -2 where the column is empty.
    - ``marker_names`` [M], ``joint_names`` [J], ``parents`` [J].
    - ``markers`` float32 [T, M, 3] true marker positions (no noise), ``occluded`` bool [T, M].
    - ``joint_positions`` float32 [T, J, 3], ``local_rotvecs`` float32 [T, J, 3] local
      rotations as rotation vectors (root: global; ``rotations.rotvec_to_matrix`` gives
      matrices), ``twist_angles`` float32 [T, J] (radians, about each bone axis),
      ``bone_offsets`` [J, 3], ``bone_axes`` [J, 3], ``marker_offsets`` [M, 3],
      ``marker_joints`` [M].
    - ``swaps`` int [S, 4]: (first frame, end frame, marker a, marker b).
    - ``subject_*`` subject parameters, ``noise``, ``seed``, ``rate``, ``global_yaw``,
      ``global_shift``.
    """
    layout = load_layout(layout)
    cfg = noise_config(noise)
    if n_frames < 2:
        raise RomoError(f"--frames must be at least 2, got {n_frames}")
    rng = np.random.default_rng(seed)
    subject = subject or sample_subject(layout, rng)
    if motion is None:
        motion = procedural_motion(n_frames, rng, rate, subject.skeleton, hands=hands, weights=weights)
    T = motion.n_frames
    R = rotvec_to_matrix(motion.rotvec)
    yaw, shift = _global_transform(cfg, rng)
    Ry = yaw_matrix(yaw)
    R[:, 0] = Ry @ R[:, 0]
    root = motion.root_pos @ Ry.T + shift
    G, P, markers = pose_markers(subject, layout, R, root)

    occ = occlusion_mask(layout, T, cfg, rng)
    noisy = markers + _shift_noise(layout, T, cfg, rng)
    src, breaks, swaps = _swap_streams(markers, layout, cfg, rng, rate)
    tracks = []  # (start, end, label per frame [L], positions [L, 3])
    frames = np.arange(T)[:, None]
    vis_stream = ~occ[frames, src]
    for k in range(layout.n_markers):
        vis = vis_stream[:, k].copy()
        cut = vis & breaks[:, k]
        for a, b in true_runs(vis):
            edges = [a] + [int(t) for t in np.flatnonzero(cut[a:b]) + a if t > a] + [b]
            for s, e in zip(edges[:-1], edges[1:]):
                lab = src[s:e, k]
                tracks.append((s, e, lab, noisy[np.arange(s, e), lab]))
    for s, pos in _ghost_tracks(markers, layout, cfg, rng, rate):
        tracks.append((s, s + len(pos), np.full(len(pos), -1), pos))
    col_of, C = _pack(tracks, T, pack)
    positions = np.full((T, C, 3), np.nan, dtype=np.float32)
    point_marker = np.full((T, C), -2, dtype=np.int16)
    for (s, e, lab, pos), c in zip(tracks, col_of):
        positions[s:e, c] = pos
        point_marker[s:e, c] = lab
    cap = Capture(positions=positions, labels=[f"*{i}" for i in range(C)], frame_rate=rate,
                  residuals=np.where(np.isnan(positions[..., 0]), np.nan, 0.0005).astype(np.float32),
                  source_units="mm", name="synth")
    local = R.copy()
    truth = {
        "point_marker": point_marker,
        "marker_names": np.array(layout.names),
        "joint_names": np.array(JOINT_NAMES),
        "parents": np.array(PARENTS),
        "markers": markers.astype(np.float32),
        "occluded": occ,
        "joint_positions": P.astype(np.float32),
        "local_rotvecs": matrix_to_rotvec(local).astype(np.float32),
        "twist_angles": twist_angles(local, subject.skeleton).astype(np.float32),
        "bone_offsets": subject.skeleton.offsets,
        "bone_axes": subject.skeleton.bone_axis,
        "marker_offsets": subject.marker_offsets,
        "marker_joints": layout.joints,
        "swaps": np.array(swaps, dtype=np.int64).reshape(-1, 4),
        "noise": np.array(cfg.name), "seed": np.array(seed), "rate": np.array(rate),
        "layout": np.array(layout.name),
        "global_yaw": np.array(yaw), "global_shift": shift,
    }
    for k, v in subject.params.items():
        truth[f"subject_{k}"] = np.array(v)
    return Take(cap, truth)


# ---------------------------------------------------------------- fast batches


@dataclass
class FrameBatch:
    """Independent frames, each a shuffled point cloud padded to ``points.shape[1]``."""

    points: np.ndarray  # float32 [N, P, 3], metres world (Z up); padding rows are 0
    mask: np.ndarray  # bool [N, P], True for a real point
    labels: np.ndarray  # int16 [N, P]: marker index in layout order, -1 ghost, -2 padding
    markers: np.ndarray  # float32 [N, M, 3] true (noise-free) marker positions
    visible: np.ndarray  # bool [N, M]: the marker is in the cloud
    joints: np.ndarray  # float32 [N, J, 3] joint positions
    local_rot: np.ndarray  # float32 [N, J, 3, 3] local rotations (root: global)
    offsets: np.ndarray  # float32 [N, J, 3] the frame's subject's bone offsets
    twist: Optional[np.ndarray] = None  # float32 [N, J] twist angles (``with_twist``)


def checked_rom_share(share: float, name: str = "the ROM share") -> float:
    """``share`` of a MotionPool's poses from ROMs, refused outside 0..1 (1 excluded: the pool
    keeps procedural poses)."""
    if not 0.0 <= share < 1.0:
        raise RomoError(f"{name} must be in 0..1 (1 excluded), got {share}")
    return share


class MotionPool:
    """Pre-generated procedural poses (local rotation matrices, float32)
    from which batches draw frames; poses are spaced ``spacing`` seconds apart in many
    independent clips, and the pool regenerates itself after ``reuse`` passes."""

    def __init__(self, rng: np.random.Generator, size: int = 24000, spacing: float = 0.1,
                 clip_frames: int = 600, reuse: int = 24, weights: Optional[dict] = None, rom_share: float = 0.0):
        self.rng, self.size, self.spacing, self.clip, self.reuse = rng, size, spacing, clip_frames, reuse
        self.weights = weights  # activity weights for procedural_motion (None: its defaults)
        # share of the poses from calibration ROMs (synth.rom: T-pose, joint sweeps, the fingers'
        # tendon glides), which the procedural activities do not hold
        self.rom_share = checked_rom_share(rom_share)
        self.rot = None  # float32 [size, J, 3, 3] local rotations
        self.used = 0

    def _refill(self):
        ref = make_skeleton()
        rvs = []
        n_rom = int(round(self.rom_share * self.size))
        if n_rom:
            from .rom import rom_motion  # rom builds on this module
            while sum(len(r) for r in rvs) < n_rom:  # ROMs of 20-40 s, a pose every `spacing` s
                rvs.append(rom_motion(self.rng, float(self.rng.uniform(20.0, 40.0)), 1.0 / self.spacing, ref).rotvec)
            rvs = [np.concatenate(rvs)[:n_rom]]
        for _ in range(int(np.ceil((self.size - n_rom) / self.clip))):
            m = procedural_motion(self.clip, self.rng, skeleton=ref,
                                  times=np.arange(self.clip) * self.spacing + self.rng.uniform(0, 1000),
                                  weights=self.weights)
            rvs.append(m.rotvec)  # root heading is random anyway (batches add a yaw)
        self.rot = rotvec_to_matrix(np.concatenate(rvs)[: self.size].astype(np.float32))
        self.used = 0

    def draw(self, n: int) -> np.ndarray:
        """Local rotations float32 [n, J, 3, 3] of n random pool poses."""
        if self.rot is None or self.used >= self.reuse * self.size:
            self._refill()
        self.used += n
        return self.rot[self.rng.integers(0, len(self.rot), n)]


_DEFAULT_POOL: List[MotionPool] = []  # one per process, made on first use


def sample_frames(layout, n: int, rng: np.random.Generator, noise="production", max_points: Optional[int] = None,
                  frames_per_subject: int = 256, pool: Optional[MotionPool] = None,
                  with_twist: bool = False, workers: int = 2) -> FrameBatch:
    """A batch of ``n`` independent synthetic frames for training.

    Args:
        layout: a Layout or layout name/path ("production", "cmu41", "my.toml").
        n: number of frames.
        rng: numpy Generator; the same generator state and pool state give the same batch
            (pass your own ``pool`` for exact reproducibility).
        noise: preset name or NoiseConfig. Used here: per-part ``occlusion`` (i.i.d. per
            sample), ``frame_ghosts`` (0-3 ghosts per part per frame, drawn from a Gaussian
            at the part's marker centre with the part's per-axis spread, SOMA style),
            ``measurement_sd``/``shift_*``/``uniform_jitter``, ``rotate``/``translate``.
        max_points: padded cloud size P (default: markers + 3 ghosts per part).
        frames_per_subject: frames sharing one random subject (proportions, placement).
        pool: a MotionPool to draw poses from (default: one shared per process, kept
            between calls; its first fill takes a few seconds).
        with_twist: also compute twist angles (slower).
        workers: threads for large batches (numpy releases the GIL; 2 suits 2 cores).

    Returns a FrameBatch (see its fields; all float32). Each frame's points are shuffled;
    ``labels`` gives the true marker index of every point (-1 ghost, -2 padding). Frames
    whose visible markers and ghosts exceed ``max_points`` are truncated (ghosts first).
    Poses come from the procedural generator (all activities, fingers included), each
    frame is turned by a random yaw and moved by the preset's translation, and the lowest
    marker sits one marker radius above the floor.
    """
    layout = load_layout(layout)
    cfg = noise_config(noise)
    if pool is None:
        if not _DEFAULT_POOL:
            _DEFAULT_POOL.append(MotionPool(np.random.default_rng(rng.integers(1 << 62))))
        pool = _DEFAULT_POOL[0]
    R = pool.draw(n)
    chunks = max(1, min(workers, n // 4096))
    if chunks == 1:
        return _sample_chunk(layout, cfg, R, rng, max_points, frames_per_subject, with_twist)
    from concurrent.futures import ThreadPoolExecutor
    edges = np.linspace(0, n, chunks + 1).astype(int)
    rngs = rng.spawn(chunks)
    with ThreadPoolExecutor(chunks) as ex:
        parts = list(ex.map(lambda k: _sample_chunk(layout, cfg, R[edges[k]:edges[k + 1]], rngs[k], max_points,
                                                     frames_per_subject, with_twist), range(chunks)))
    out = {f: np.concatenate([getattr(p, f) for p in parts]) for f in
           ("points", "mask", "labels", "markers", "visible", "joints", "offsets")}
    twist = np.concatenate([p.twist for p in parts]) if with_twist else None
    return FrameBatch(local_rot=R, twist=twist, **out)


def _sample_chunk(layout, cfg, R, rng, max_points, frames_per_subject, with_twist) -> FrameBatch:
    n, M = len(R), layout.n_markers
    # random subjects, one per chunk of frames
    n_sub = int(np.ceil(n / frames_per_subject))
    subs = [sample_subject(layout, rng) for _ in range(n_sub)]
    which = np.repeat(np.arange(n_sub), frames_per_subject)[:n]
    f32 = np.float32
    offsets = np.stack([s.skeleton.offsets for s in subs]).astype(f32)[which]
    moffs = np.stack([s.marker_offsets for s in subs]).astype(f32)[which]
    yaw, shift = _global_transform(cfg, rng, n)
    R[:, 0] = yaw_matrix(yaw).astype(f32) @ R[:, 0]
    G, P = forward_kinematics(R, offsets, np.zeros((n, 3), dtype=f32))
    markers = attach(G, P, layout.joints, moffs)
    # floor contact: lowest marker of the feet sits one marker radius above z = 0
    low = markers[..., 2].min(1) - layout.radii.min()
    lift = shift.astype(f32)
    lift[:, 2] = -low
    P += lift[:, None]
    markers += lift[:, None]
    noisy = markers + _shift_noise(layout, n, cfg, rng, f32)
    visible = rng.random((n, M), dtype=f32) >= _rate(cfg.occlusion, layout)[None]
    # ghosts per part: a Gaussian at the part's marker centre with its per-axis spread
    ghosts = []
    probs = np.asarray(cfg.frame_ghosts, dtype=np.float64)
    probs = probs / probs.sum()
    for part in PARTS:
        idx = layout.part_markers(part)
        if len(idx) == 0 or probs[0] >= 1.0:
            continue
        count = rng.choice(len(probs), size=n, p=probs)
        pm = markers[:, idx]
        centre = pm.mean(axis=1)
        sd = np.sqrt(np.maximum((pm * pm).mean(axis=1) - centre * centre, 0))
        g = centre[:, None] + rng.standard_normal((n, len(probs) - 1, 3), dtype=f32) * sd[:, None]
        gmask = np.arange(len(probs) - 1)[None] < count[:, None]
        ghosts.append(np.where(gmask[..., None], g, np.nan))
    K = sum(g.shape[1] for g in ghosts)
    Pmax = max_points or (M + K)
    allpts = np.concatenate([noisy] + ghosts, 1) if ghosts else noisy
    lab = np.concatenate([np.broadcast_to(np.arange(M), (n, M))] + [np.full((n, g.shape[1]), -1) for g in ghosts], 1)
    valid = np.concatenate([visible] + [~np.isnan(g[..., 0]) for g in ghosts], 1)
    # shuffle valid points first (random keys), padding last; ghosts lose ties when truncating
    key = rng.random(valid.shape, dtype=f32) + np.where(valid, f32(0), f32(3))
    if Pmax < valid.shape[1]:
        key = key + np.where(lab < 0, f32(1), f32(0)) * (valid.sum(1, keepdims=True) > Pmax)
    order = np.argsort(key, axis=1)[:, :Pmax]
    if Pmax > order.shape[1]:
        order = np.concatenate([order, np.full((n, Pmax - order.shape[1]), -1)], 1)
    rows = np.arange(n)[:, None]
    pad = order < 0
    o = np.where(pad, 0, order)
    mask = valid[rows, o] & ~pad
    pts = np.where(mask[..., None], allpts[rows, o], f32(0))
    labels = np.where(mask, lab[rows, o], -2).astype(np.int16)
    vis_out = np.zeros((n, M), dtype=bool)
    r, c = np.nonzero(labels >= 0)
    vis_out[r, labels[r, c]] = True
    batch = FrameBatch(points=pts, mask=mask, labels=labels, markers=markers,
                       visible=vis_out, joints=np.ascontiguousarray(P), local_rot=R, offsets=offsets)
    if with_twist:
        from ..body.skeleton import swing_twist
        batch.twist = swing_twist(R, bone_axes(subs[0].skeleton))[1].astype(np.float32)
    return batch
