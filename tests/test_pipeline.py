"""pipeline.process_take: its stages reported in order, and the same labels as label_capture."""

import numpy as np

from conftest import studio_placed
from romo_blender.labelling.networks import label_capture
from romo_blender.pipeline import process_take


def stages(calls):
    """The stage names in order, each once per stretch."""
    return [s for i, (s, _) in enumerate(calls) if i == 0 or calls[i - 1][0] != s]


def test_stages_are_reported_in_order(label_models):
    from romo_blender.synth.takes import generate_take
    capture = generate_take("production", n_frames=260, seed=6).capture
    calls = []
    result = process_take(capture, "production", progress=lambda stage, fraction: calls.append((stage, fraction)))
    assert stages(calls) == ["reading", "labelling", "tracklets", "solving"]
    labelling = [f for s, f in calls if s == "labelling"]
    assert labelling[0] == 0.0 and labelling[-1] == 1.0 and len(labelling) == 3  # per 256-frame chunk
    assert all(a <= b for a, b in zip(labelling, labelling[1:]))
    solving = [f for s, f in calls if s == "solving"]
    assert solving[0] == 0.0 and solving[-1] == 1.0 and all(a <= b for a, b in zip(solving, solving[1:]))
    # the labelling the pipeline reports in two stages is label_capture's own, through tracklets
    direct = label_capture(capture, "production")
    np.testing.assert_array_equal(result.tracklet_ids, direct.tracklet_ids)
    np.testing.assert_array_equal(result.confidence, direct.confidence)


def test_a_subject_checks_the_labels_and_its_solve_is_kept(label_models, solver_model):
    """With a subject the labels are held to the performer's calibration before the labelled
    C3D is written (stage ``checking labels``), and the check's solve is the take's; without
    one the labels are the networks'."""
    from romo_blender.body.layouts import load_layout
    from romo_blender.body.skeleton import JOINT_NAMES
    from romo_blender.io.subject_file import SubjectFile
    from romo_blender.labelling.labelled_take import assemble
    from romo_blender.solving.hybrid_ik import truth_skeleton
    from romo_blender.solving.solve import solve_capture
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    take = generate_take(studio_placed(layout), 240, seed=34, noise="production")
    sub = SubjectFile("true", "production", truth_skeleton(take.truth), take.truth["marker_offsets"],
                      list(layout.names), [JOINT_NAMES[j] for j in layout.joints])
    truth = np.where(take.truth["point_marker"] >= 0, take.truth["point_marker"], -1)
    vis = take.capture.visible
    plain = process_take(take.capture, layout, solve=False)
    calls, staged = [], []
    checked = process_take(take.capture, layout, subject=sub, on_labelled=lambda r: staged.append(r.labels.copy()),
                           progress=lambda stage, fraction: calls.append((stage, fraction)))
    assert stages(calls) == ["reading", "labelling", "tracklets", "checking labels"]  # its solve is the take's
    assert plain.subject_changed == 0 and checked.subject_changed == (checked.labels != plain.labels).sum() > 20
    acc = lambda labels: (labels == truth)[vis].mean()
    assert acc(checked.labels) > acc(plain.labels) + 0.002  # 99.46 -> 99.86 % when written
    np.testing.assert_array_equal(staged[0], checked.labels)  # the labelled C3D holds the checked labels
    again = solve_capture(assemble(take.capture, checked.labels, layout.names).markers, layout, subject=sub)
    np.testing.assert_allclose(checked.solved.local_rot, again.local_rot, atol=1e-9)
