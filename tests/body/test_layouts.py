"""Marker layouts: bundled files, user files, validation errors."""

import os

import numpy as np
import pytest

from romo_blender.body.layouts import available_layouts, load_layout
from romo_blender.body.skeleton import make_skeleton
from romo_blender.body.subject import _marker_kinds, place_markers
from romo_blender.constants import SHARED_DATA
from romo_blender.errors import RomoError
from romo_blender.synth.takes import generate_take

SHARED_CMU = os.path.join(SHARED_DATA, "c3d", "real", "cmu_85_02.c3d")
CMU41 = ("LFWT RFWT LBWT RBWT LTHI LKNE LSHN LANK LHEE LMT5 LTOE RTHI RKNE RSHN RANK RHEE RMT5 RTOE "
         "CLAV STRN C7 T10 RBAC LFHD RFHD LBHD RBHD LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA RELB "
         "RFRM RWRA RWRB RFIN").split()
HAND = "THM3 THM6 IDX3 IDX6 MID0 MID6 RNG3 RNG6 PNK3 PNK6".split()


def test_bundled_layouts():
    assert {"production", "cmu41"} <= set(available_layouts())
    prod = load_layout("production")
    assert prod.n_markers == 77
    assert len(prod.part_markers("body")) == 57
    assert [prod.names[i] for i in prod.part_markers("left_hand")] == ["L" + h for h in HAND]
    assert [prod.names[i] for i in prod.part_markers("right_hand")] == ["R" + h for h in HAND]
    for name in ("ARIEL", "LFHD", "LKNE", "RTOE", "LIHAND", "ROHAND", "LMWT"):
        assert name in prod.names
    cmu = load_layout("cmu41")
    assert cmu.names == CMU41 and set(cmu.parts) == {"body"}
    assert np.all(np.linalg.norm(prod.offsets, axis=1) < 0.5)


def test_markers_sit_where_their_names_say():
    from romo_blender.body.subject import reference_subject
    from romo_blender.body.skeleton import forward_kinematics, attach
    lay = load_layout("production")
    sub = reference_subject(lay)
    R = np.broadcast_to(np.eye(3), (1, 52, 3, 3))
    G, P = forward_kinematics(R, sub.skeleton.offsets, sub.skeleton.offsets[:1])
    m = attach(G, P, lay.joints, sub.marker_offsets)[0]
    pos = dict(zip(lay.names, m))
    assert pos["LFHD"][0] > 0 > pos["RFHD"][0]  # left is +X
    assert pos["LFHD"][1] < pos["LBHD"][1]  # front is -Y
    assert pos["ARIEL"][2] > pos["LFHD"][2] > pos["C7"][2] > pos["T10"][2] > pos["LFWT"][2]
    assert pos["LKNE"][0] > P[0, 4, 0]  # lateral knee
    assert pos["LTOE"][1] < pos["LHEL"][1] and pos["LHEL"][2] < 0.06


def test_user_layout_file(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0.1]\npart = "body"\n'
                 '[[marker]]\nname = "B"\njoint = "left_wrist"\noffset = [0.05, 0, 0.02]\npart = "left_hand"\nstick = 0.02\n')
    lay = load_layout(str(p))
    assert lay.name == "mine" and lay.names == ["A", "B"] and lay.sticks[1] == 0.02
    assert lay.parts == ["body", "left_hand"]


BAD = [
    ('name = "x"\n', "no markers"),
    ('[[marker]]\nname = "A"\njoint = "tail"\noffset = [0, 0, 0]\npart = "body"\n', "unknown joint 'tail'"),
    ('[[marker]]\nname = "A"\njoint = "head"\npart = "body"\n', "missing 'offset'"),
    ('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0]\npart = "body"\n', r"offset must be \[x, y, z\]"),
    ('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 120]\npart = "body"\n', "more than 0.5 m"),
    ('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "torso"\n', "part must be one of"),
    ('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\n' * 2, "duplicate marker name 'A'"),
    ('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\ncolour = 1\n', "unknown key"),
    ('[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\nstick = -1\n', "must not be negative"),
    ('[[marker]]\nname = "*3"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\n', "name must be"),
    ('[[marker]\nname = "A"\n', "not valid TOML"),
    ('[placement]\nsegment_span = [0.9, 0.2]\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\n'
     'part = "body"\n', "segment_span must satisfy"),
    ('[placement]\nwidth = 1\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\n',
     "placement: unknown key"),
    ('[placement]\nmirrored = ["B"]\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\n',
     "mirrored: unknown marker"),
    ('[placement]\nmirrored = ["A"]\nmirror_probability = 2\n[[marker]]\nname = "A"\njoint = "head"\n'
     'offset = [0, 0, 0]\npart = "body"\n', "mirror_probability must be 0..1"),
    ('[placement]\nwrist_width = [0.1, 1.0]\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\n'
     'part = "body"\n', "wrist_width must satisfy 0.3 <= low"),
    ('[placement]\ntorso_shift = 0.05\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\n'
     'part = "body"\n', "torso_shift must be .low, high."),
    ('[placement]\njoint_markers = ["B"]\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\n'
     'part = "body"\n', "joint_markers: unknown marker"),
    ('[placement]\njoint_markers = "A"\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\n'
     'part = "body"\n', "joint_markers must be a list of marker names"),
    ('wrist_bars = [["A", "B", "C"]]\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\n',
     "four different ones each"),
    ('wrist_bars = [["A", "B", "C", "D"]]\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\n'
     'part = "body"\n', r"wrist_bars: unknown marker\(s\) \['B', 'C', 'D'\]"),
    ('wrist_bars = "A"\n[[marker]]\nname = "A"\njoint = "head"\noffset = [0, 0, 0]\npart = "body"\n',
     "wrist_bars must be a list"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_layout_validation_errors(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(RomoError, match=message) as err:
        load_layout(str(p))
    assert str(p) in str(err.value)


def test_unknown_layout_name_and_missing_file(tmp_path):
    with pytest.raises(RomoError, match="unknown layout 'nope'.*production"):
        load_layout("nope")
    with pytest.raises(RomoError, match="not found"):
        load_layout(str(tmp_path / "missing.toml"))


@pytest.mark.shared
@pytest.mark.skipif(not os.path.exists(SHARED_CMU), reason="needs ../shared/data (CMU take 85_02)")
def test_cmu41_matches_real_take_labels_and_distances():
    from romo_blender.io.c3d_io import read_c3d
    from romo_blender.body.subject import reference_subject
    from romo_blender.synth.takes import pose_markers
    from romo_blender.synth.motion import neutral_pose
    from romo_blender.body.rotations import rotvec_to_matrix
    cap = read_c3d(SHARED_CMU)
    lay = load_layout("cmu41")
    assert set(cap.labels) == set(lay.names)
    real = cap.positions[:, [cap.labels.index(n) for n in lay.names]].astype(float)
    sub = reference_subject(lay)
    _, _, gen = pose_markers(sub, lay, rotvec_to_matrix(neutral_pose(1)), np.array([[0, 0, 1.0]]))
    errs = []
    for a in range(lay.n_markers):
        for b in range(a + 1, lay.n_markers):
            if lay.joints[a] == lay.joints[b]:  # rigid pair
                d = np.median(np.linalg.norm(real[:, a] - real[:, b], axis=1))
                errs.append(abs(np.linalg.norm(gen[0, a] - gen[0, b]) / d - 1))
    assert np.median(errs) < 0.02 and max(errs) < 0.05


def test_lab_placement_moves_each_kind_of_marker_its_own_way():
    from romo_blender.body.skeleton import bone_axes, make_skeleton
    from romo_blender.body.subject import lab_placement
    cmu = load_layout("cmu41")
    assert cmu.placement["probability"] == 0.5
    skel = make_skeleton(1.75)
    placed = lab_placement(cmu, skel, cmu.offsets, np.random.default_rng(1))
    moved = np.linalg.norm(placed - cmu.offsets, axis=1)
    names = {cmu.names[i] for i in np.flatnonzero(moved > 1e-9)}
    # mid-bone limb, knee/ankle/elbow, wrist bar, trunk, foot, pelvis and head markers
    assert {"LUPA", "RTHI", "LSHN", "RFRM", "LKNE", "LANK", "LELB", "RWRA", "T10", "LHEE", "LFWT", "LFHD"} <= names
    assert not names & {"LSHO", "RSHO"}  # nothing moves the shoulder markers
    # a turn about the bone keeps a joint marker's distance from the bone and its place along it
    axes = bone_axes(skel)
    k = cmu.names.index("LKNE")
    a = axes[cmu.joints[k]]
    assert np.isclose(placed[k] @ a, cmu.offsets[k] @ a)
    perp = lambda v: np.linalg.norm(v - (v @ a) * a)  # noqa: E731
    assert np.isclose(perp(placed[k]), perp(cmu.offsets[k]))
    # the wrist bar moves as one bar: both ends turn by the same angle about the forearm
    wa, wb = cmu.names.index("LWRA"), cmu.names.index("LWRB")
    f = axes[cmu.joints[wa]]

    def angle(u, v):
        u, v = u - (u @ f) * f, v - (v @ f) * f
        return np.degrees(np.arctan2(np.cross(u, v) @ f, u @ v))
    assert np.isclose(angle(cmu.offsets[wa], placed[wa]), angle(cmu.offsets[wb], placed[wb]), atol=1e-6)
    assert np.isclose((placed[wa] - cmu.offsets[wa]) @ f, (placed[wb] - cmu.offsets[wb]) @ f)
    # the asymmetric back marker goes to the other shoulder blade for some subjects
    rbac = cmu.names.index("RBAC")
    sides = {np.sign(lab_placement(cmu, skel, cmu.offsets, np.random.default_rng(s))[rbac, 0]) for s in range(12)}
    assert sides == {-1.0, 1.0}


def test_production_placement_turns_the_top_of_limb_markers_and_keeps_mid_waist_markers_front():
    # another lab (vicon53) puts production's kneecap and back-of-elbow markers on the inside of
    # the knee and elbow: start_around turns them about their bone; the side waist markers
    # (LMWT/RMWT, barely behind the hip line) spread with the front ones, not by the back factor
    from romo_blender.body.skeleton import bone_axes, make_skeleton
    from romo_blender.body.subject import lab_placement
    prod = load_layout("production")
    skel = make_skeleton(1.75)
    kinds = dict(zip(prod.names, _marker_kinds(prod, skel, prod.offsets)[0]))
    assert kinds["LKNU"] == kinds["RBEL"] == "start" and kinds["LKNE"] == "joint" and kinds["LTHI"] == "mid"
    axes = bone_axes(skel)
    k = prod.names.index("LKNU")
    a = axes[prod.joints[k]]
    turns = []
    for seed in range(40):
        placed = lab_placement(prod, skel, prod.offsets, np.random.default_rng(seed))
        u, v = prod.offsets[k] - (prod.offsets[k] @ a) * a, placed[k] - (placed[k] @ a) * a
        turns.append(np.degrees(np.arctan2(np.cross(u, v) @ a, u @ v)))
        assert np.isclose(placed[k] @ a, prod.offsets[k] @ a)  # a turn: same place along the bone
        mwt, fwt, bwt = (prod.names.index(n) for n in ("LMWT", "LFWT", "LBWT"))
        front = placed[fwt, 0] / prod.offsets[fwt, 0]
        assert np.isclose(placed[mwt, 0] / prod.offsets[mwt, 0], front)
        assert 0.9 <= front <= 1.5 and placed[bwt, 0] / prod.offsets[bwt, 0] <= 2.1 + 1e-9
    lo, hi = prod.placement["start_around"]
    assert lo <= min(turns) < -50 and 50 < max(turns) <= hi


def _close_body_pairs(layout, skel, offsets, gap, skip=()):
    """Pairs of body markers (names) closer than ``gap`` in the rest pose, ``skip`` names left out."""
    keep = [i for i, p in enumerate(layout.parts) if p == "body" and layout.names[i] not in skip]
    world = skel.rest_positions()[np.asarray(layout.joints)[keep]] + offsets[keep]
    d = np.linalg.norm(world[:, None] - world[None], axis=-1)
    return {(layout.names[keep[i]], layout.names[keep[j]]) for i, j in zip(*np.nonzero(np.triu(d < gap, 1)))}


def test_other_lab_placement_keeps_turned_markers_apart_and_spaced_subjects_as_drawn(monkeypatch):
    # the symmetric turns once put the back-of-elbow marker on the elbow marker, a shoulder
    # marker on the top-of-shoulder one (within 2 cm in 47 % of such subjects): two labels no
    # network can tell apart, a placement no lab uses
    import romo_blender.body.subject as subject
    prod = load_layout("production")
    skel = make_skeleton(1.75)
    base = place_markers(prod, skel)
    bar = ("LFRM", "RFRM", "LIWR", "LOWR", "RIWR", "ROWR")  # the bar moves after, FRM keeps BAR_GAP along it
    spaced = [subject.lab_placement(prod, skel, base, np.random.default_rng(s)) for s in range(30)]
    for placed in spaced:
        assert not _close_body_pairs(prod, skel, placed, subject.MARKER_GAP - 1e-6, skip=bar)
    monkeypatch.setattr(subject, "MARKER_GAP", 0.0)
    free = [subject.lab_placement(prod, skel, base, np.random.default_rng(s)) for s in range(30)]
    crowded = [bool(_close_body_pairs(prod, skel, f, 0.04, skip=bar)) for f in free]
    assert sum(crowded) >= 5 and any(_close_body_pairs(prod, skel, f, 0.02, skip=bar) for f in free)
    for placed, f, was_crowded in zip(spaced, free, crowded):
        if not was_crowded:
            np.testing.assert_array_equal(placed, f)


def test_layout_summary_counts_markers_by_part():
    from romo_blender.body.layouts import layout_summary
    count, text = layout_summary("production")
    assert count == 77 and text.endswith("(57 body + 10 left hand + 10 right hand)") and "LocalMoCap" in text
    assert layout_summary("cmu41") == (41, "CMU Graphics Lab 41-marker body set (CMU and HDM05 takes) (41 body)")


def test_named_joint_markers_stay_at_their_joint():
    # pig's measured knee offsets sit at 0.81-0.83 of the thigh, where a marker counts as
    # mid-thigh and slides along it; placement.joint_markers keeps them at the knee.
    pig = load_layout("pig")
    skel = make_skeleton(pig.reference_height)
    kinds = dict(zip(pig.names, _marker_kinds(pig, skel, place_markers(pig, skel))[0]))
    assert kinds["LKNE"] == kinds["RKNE"] == "joint" and kinds["LTHI"] == "mid"
    for seed in (2001, 2002, 2003):  # these seeds put RKNE 0.59-0.74 m from RANK before
        X = generate_take(pig, n_frames=30, seed=seed, noise="clean").truth["markers"]
        knee_ankle = np.linalg.norm(X[:, pig.index("RKNE")] - X[:, pig.index("RANK")], axis=-1)
        assert np.median(knee_ankle) < 0.55


def test_shipped_layouts_name_their_wrist_bars():
    for name in ("cmu41", "pig", "production", "frontwaist"):
        layout = load_layout(name)
        assert len(layout.wrist_bars) == 2 and all(n in layout.names for bar in layout.wrist_bars for n in bar)


def test_forearm_marker_stays_above_the_wrist_bar():
    # another lab's bar slid up the forearm and a forearm marker slid down it crossed in
    # about 1 % of the generated subjects (FRM below WRA, as on no real forearm)
    from romo_blender.body.subject import BAR_GAP, sample_subject
    from romo_blender.body.skeleton import JOINT_NAMES
    layout = load_layout("cmu41")
    rng = np.random.default_rng(5)
    elbow = JOINT_NAMES.index("left_elbow")
    for _ in range(300):
        subject = sample_subject(layout, rng, stick_prob=0.0)
        rest = subject.skeleton.rest_positions()
        wrist = rest[JOINT_NAMES.index("left_wrist")]
        along = lambda n: float((rest[elbow] + subject.marker_offsets[layout.index(n)] - rest[elbow])
                                @ (wrist - rest[elbow]) / np.linalg.norm(wrist - rest[elbow]))
        length = np.linalg.norm(wrist - rest[elbow])
        # the subject's own tangential jitter (1-2 cm) comes after the placement
        assert along("LFRM") < min(along("LWRA"), along("LWRB")) - BAR_GAP * length + 0.05


def test_placement_share_places_every_subject_or_none_and_bad_shares_are_refused():
    # a placement variant's networks label only takes placed another lab's way: trained with
    # --placement-share 1, every subject they see is placed so (the layout itself unchanged)
    from romo_blender.body.layouts import with_placement_share
    prod = load_layout("production")
    skel = make_skeleton(1.75)
    every, never = with_placement_share(prod, 1.0), with_placement_share(prod, 0.0)
    assert prod.placement["probability"] == 0.5 and with_placement_share(prod, None) is prod
    plain = place_markers(never, skel)
    placed = [not np.allclose(place_markers(every, skel, np.random.default_rng(s)),
                              place_markers(never, skel, np.random.default_rng(s)), atol=0.02) for s in range(8)]
    assert all(placed)
    assert np.array_equal(place_markers(prod, skel), plain)  # without a draw nothing is placed
    for bad in (-0.1, 1.5):
        with pytest.raises(RomoError, match="--placement-share must be in 0..1"):
            with_placement_share(prod, bad)
    fixed = load_layout("frontwaist")
    assert not fixed.placement
    with pytest.raises(RomoError, match="no \\[placement\\] table"):
        with_placement_share(fixed, 1.0)
