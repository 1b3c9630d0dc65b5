"""Start a new layout's networks from another layout's shipped ones (``train ... --from LAYOUT``).

Everything that does not depend on which markers a layout has (the point backbones, the
alignment and segmentation heads, the solver's hidden layers and outputs) is copied. What
does depend on it is mapped marker by marker: a marker of the new layout *shares* a source
marker when both have one name, or ride one joint with offsets within ``SHARED_CM`` (the same
landmark under another name or placed by another lab: Plug-in Gait's LASI is cmu41's LFWT).
A shared marker keeps its label head row (labellers) or its input columns and standardisation
(solvers); a new or moved marker gets a fresh head row, or zero input weights (it starts
ignored and is learned), so the copied network starts as the source network on the markers
they share.
"""

import numpy as np

from ..errors import RomoError

SHARED_CM = 5.0  # same joint, offsets closer than this: the same marker (placement differs by lab)


def marker_map(new, src, shared_cm: float = SHARED_CM) -> dict:
    """{new marker name: (source marker name, why)} for the shared markers: by name first, then
    each remaining pair on one joint and part, closest offsets first, within ``shared_cm``."""
    out = {n: (n, "same name") for n in new.names if n in src.names}
    used = {s for s, _ in out.values()}
    pairs = []
    for i, n in enumerate(new.names):
        if n in out:
            continue
        for k, s in enumerate(src.names):
            if s in used or src.joints[k] != new.joints[i] or src.parts[k] != new.parts[i]:
                continue
            d = 100.0 * float(np.linalg.norm(new.offsets[i] - src.offsets[k]))
            if d < shared_cm:
                pairs.append((d, n, s))
    for d, n, s in sorted(pairs):
        if n not in out and s not in used:
            out[n] = (s, f"same joint, {d:.1f} cm apart")
            used.add(s)
    return out


def rows(new_names, src_names, mapping) -> np.ndarray:
    """Source index of each new name (-1: new)."""
    idx = {s: k for k, s in enumerate(src_names)}
    return np.array([idx.get(mapping[n][0], -1) if n in mapping else -1 for n in new_names])


def _copy_rows(dst, src, take, axis=0):
    out = dst.copy()
    have = take >= 0
    sl = [slice(None)] * dst.ndim
    sl[axis] = np.flatnonzero(have)
    out[tuple(sl)] = np.take(src, take[have], axis=axis)
    return out


def label_state(src_state: dict, dst_state: dict, src_labels, dst_labels, mapping) -> dict:
    """A labeller's state for the new label order: the backbone and null copied, head rows of
    shared labels copied, the others left as initialised. States are {name: numpy array}."""
    take = rows(dst_labels, src_labels, mapping) if dst_labels is not None else None
    out = {}
    for k, v in dst_state.items():
        s = src_state[k]
        if take is not None and k in ("head.weight", "head.bias"):
            out[k] = _copy_rows(v, s, take)
        elif s.shape != v.shape:
            raise RomoError(f"cannot start from that model: {k} is {s.shape}, the new layout needs {v.shape}")
        else:
            out[k] = s
    return out


def solver_state(src_state: dict, dst_state: dict, src_names, dst_names, mapping) -> dict:
    """A part solver's state for the new input markers: the input layer's columns of shared
    markers (xyz and visibility) and their standardisation copied; a new marker's columns 0."""
    take = rows(dst_names, src_names, mapping)
    n_src, n_dst = len(src_names), len(dst_names)
    out = {}
    for k, v in dst_state.items():
        s = src_state[k]
        if k.endswith("inp.weight"):
            w = np.zeros_like(v)
            ws = s[:, :3 * n_src].reshape(len(s), n_src, 3)
            xyz = _copy_rows(np.zeros((len(v), n_dst, 3), v.dtype), ws, take, axis=1)
            w[:, :3 * n_dst] = xyz.reshape(len(v), -1)
            w[:, 3 * n_dst:] = _copy_rows(np.zeros((len(v), n_dst), v.dtype), s[:, 3 * n_src:], take, axis=1)
            out[k] = w
        elif k.endswith(("x_mean", "x_std")):
            out[k] = _copy_rows(v, s, take)  # new markers keep the statistics of their own data
        elif s.shape != v.shape:
            raise RomoError(f"cannot start from that solver: {k} is {s.shape}, the new layout needs {v.shape}")
        else:
            out[k] = s
    return out


def describe(mapping, new_names) -> dict:
    """What the card records: shared markers (new <- source, why) and the new ones."""
    return {"shared": {n: list(mapping[n]) for n in new_names if n in mapping},
            "new": [n for n in new_names if n not in mapping]}
