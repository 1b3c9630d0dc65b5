"""What the markers can show: the solve's error floor on held-out synthetic takes.

    python tools/solve_floor.py [--takes 2] [--frames 480] [--seed 1000]

Rows: the default solve, and the same solve handed each subject's true skeleton and marker
placement ("oracle"), on clean markers (no noise, no gaps) and with production noise; then
the conditioning of one finger: the singular values of the two index-finger markers'
positions against the finger's four degrees of freedom (knuckle flexion and spread, middle
and end hinge), in mm of marker motion per degree. A direction that moves the markers by
less than the measurement noise per degree cannot be solved from the markers; only a prior
(the network) can guess it.
"""

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from romo_blender.body.layouts import load_layout  # noqa: E402
from romo_blender.body.rotations import rotvec_to_matrix  # noqa: E402
from romo_blender.body.skeleton import JOINT_INDEX, N_BODY, PARENTS, attach, forward_kinematics  # noqa: E402
from romo_blender.dev.evaluation.solve import CALIBRATED, solve_take  # noqa: E402
from romo_blender.solving.solve import SolverModel  # noqa: E402
from romo_blender.synth.takes import generate_take  # noqa: E402


def solve_rows(layout, model, takes):
    """{(noise, method): (body cm, body deg, hand cm, hand deg)} over the takes; "oracle" is
    the evaluation's calibrated solve (true skeleton and marker placement)."""
    out = {}
    for noise, tks in takes.items():
        per_take = [solve_take(take, layout, model, ("solve", CALIBRATED)) for take in tks]
        for method, key in (("solve", "solve"), ("oracle", CALIBRATED)):
            acc = [(ep[:, :N_BODY].mean(), er[:, :N_BODY].mean(), ep[:, N_BODY:].mean(), er[:, N_BODY:].mean())
                   for ep, er, _, _ in (r[key] for r in per_take)]
            out[(noise, method)] = np.mean(acc, 0)
    return out


def finger_conditioning(layout, take, frames=40, eps=1e-4):
    """Singular values [frames, 4] (mm per degree) of the index markers against its DOF."""
    t = take.truth
    rv, off = t["local_rotvecs"].astype(np.float64), np.asarray(t["bone_offsets"])
    root = t["joint_positions"][:, 0].astype(np.float64)
    mi = [layout.names.index(n) for n in ("LIDX3", "LIDX6")]
    dofs = [(JOINT_INDEX["left_index1"], 1), (JOINT_INDEX["left_index1"], 2),
            (JOINT_INDEX["left_index2"], 1), (JOINT_INDEX["left_index3"], 1)]

    def markers(r, f):
        G, P = forward_kinematics(rotvec_to_matrix(r), off, root[f:f + 1], PARENTS)
        return attach(G, P, np.asarray(layout.joints), t["marker_offsets"])[0, mi].ravel()

    out = []
    for f in np.linspace(0, len(rv) - 1, frames).astype(int):
        base = rv[f:f + 1]
        x0 = markers(base, f)
        cols = []
        for j, a in dofs:
            b = base.copy()
            b[0, j, a] += eps
            cols.append((markers(b, f) - x0) / eps)
        out.append(np.linalg.svd(np.array(cols).T, compute_uv=False) * 1000 * np.pi / 180)
    return np.array(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--takes", type=int, default=2)
    p.add_argument("--frames", type=int, default=480)
    p.add_argument("--seed", type=int, default=1000)
    a = p.parse_args()
    layout = load_layout("production")
    model = SolverModel(layout)
    takes = {n: [generate_take(layout, a.frames, seed=a.seed + k, noise=n) for k in range(a.takes)]
             for n in ("clean", "production")}
    print("| markers | solve | body MPJPE cm | body MPJRE deg | hand MPJPE cm | hand MPJRE deg |")
    print("|---|---|---|---|---|---|")
    for (noise, method), v in solve_rows(layout, model, takes).items():
        print(f"| {noise} | {method} | {v[0]:.3f} | {v[1]:.2f} | {v[2]:.3f} | {v[3]:.2f} |")
    s = finger_conditioning(layout, takes["clean"][0])
    print("index finger, marker motion per degree along its 4 directions (median over frames, mm):",
          " ".join(f"{x:.3f}" for x in np.median(s, 0)))


if __name__ == "__main__":
    main()
