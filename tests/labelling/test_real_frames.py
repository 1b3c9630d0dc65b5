"""Real labelled frames as training batches: labels follow their points, the root rotation
from the take's own solve puts the body in the template's frame."""

import numpy as np


def test_real_frames_keep_labels_and_root_frame(tmp_path):
    from romo_blender.body.layouts import load_layout
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.labelling.labelled_take import assemble
    from romo_blender.synth.takes import generate_take
    from romo_blender.training import real_frames
    layout = load_layout("cmu41")
    take = generate_take(layout, n_frames=200, seed=4, noise="clean", hands=False)
    truth = take.truth["point_marker"].astype(np.int64)
    path = tmp_path / "take.c3d"
    write_c3d(assemble(take.capture, np.where(truth >= 0, truth, -1), layout.names).markers, path)

    frames = real_frames.read_takes([str(path)], layout, step=4)
    assert frames.n_frames == 50 and frames.takes == ["take"] * 50
    pts, mask, labels, root = real_frames.sample(frames, 32, np.random.default_rng(0), layout.n_markers + 3,
                                                 jitter_m=0.0)
    assert pts.shape == (32, layout.n_markers + 3, 3) and (labels[~mask] == -2).all()
    assert ((labels == -1) & mask).any()  # ghosts were added
    lf, rf = layout.names.index("LFWT"), layout.names.index("RFWT")
    for b in range(32):
        if (labels[b] == lf).any() and (labels[b] == rf).any():
            across = root[b].T @ (pts[b][labels[b] == lf][0] - pts[b][labels[b] == rf][0])
            assert across[0] > 0.15 and abs(across[2]) < 0.08  # left is +x of the pelvis, level
    # a labelled point is where that marker is in some frame of the take (turned about Z only)
    m = layout.names.index("LKNE")
    b, p = np.argwhere(labels == m)[0]
    heights = frames.markers[:, m, 2]
    assert np.isclose(heights, pts[b, p, 2], atol=1e-5).any()


def test_a_take_of_another_naming_trains_under_the_layouts_names(tmp_path):
    # another lab's names (an alias table) and two markers the file names against anatomy
    from romo_blender.body.layouts import load_layout
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.labelling.labelled_take import assemble
    from romo_blender.synth.takes import generate_take
    from romo_blender.training import real_frames
    layout = load_layout("cmu41")
    take = generate_take(layout, n_frames=80, seed=5, noise="clean", hands=False)
    truth = take.truth["point_marker"].astype(np.int64)
    names = list(layout.names)
    lk, lt = names.index("LKNE"), names.index("LTHI")
    theirs = ["L_KNEE" if n == "LKNE" else n for n in names]
    theirs[lk], theirs[lt] = theirs[lt], theirs[lk]  # the file calls the thigh marker the knee's name
    path = tmp_path / "lab.c3d"
    write_c3d(assemble(take.capture, np.where(truth >= 0, truth, -1), theirs).markers, path)
    assert real_frames.file_names(["L_KNEE", "LTHI", "X"], layout, {"L_KNEE": "LKNE"}, [("LKNE", "LTHI")]) == \
        ["LTHI", "LKNE", "X"]
    right = real_frames.read_takes([str(path)], layout, step=1, aliases={"L_KNEE": "LKNE"},
                                   swapped=[("LKNE", "LTHI")])
    # each label holds its own marker's points again, as the generator placed them
    X = np.full((80, layout.n_markers, 3), np.nan)
    t, p = np.nonzero(truth >= 0)
    X[t, truth[t, p]] = take.capture.positions[t, p]
    np.testing.assert_allclose(right.markers[:, [lk, lt]], X[:, [lk, lt]], atol=1e-4)
    # without the naming: no knee label, and the knee marker's points under the thigh's
    bare = real_frames.read_takes([str(path)], layout, step=1)
    assert np.isnan(bare.markers[:, lk]).all()
    np.testing.assert_allclose(bare.markers[:, lt], X[:, lk], atol=1e-4)
