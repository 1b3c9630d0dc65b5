"""Body-only captures of a layout with hands (no finger markers): the take is found to have
none, and every point goes to the body network, which the hand network would otherwise
take the back-of-hand and wrist markers from (as fingers)."""

import os

import numpy as np
import pytest

from conftest import studio_placed
from romo_blender.body.layouts import load_layout
from romo_blender.dev.evaluation.label import Case
from romo_blender.errors import RomoError
from romo_blender.labelling import networks as L
from romo_blender.solving.take_summary import take_warnings
from romo_blender.synth.takes import generate_take

PROD = load_layout("production")
needs_models = pytest.mark.skipif(
    not all(os.path.isfile(p) for s in L.stages(PROD) for p in L.model_paths(PROD.name, s)),
    reason="models/production_*.onnx not trained yet")


def _take(seed, fingers=True, frames=120):
    take = generate_take(studio_placed(PROD), n_frames=frames, seed=seed, noise="production")
    case = Case(take.capture, take.truth["point_marker"].astype(np.int64))
    if not fingers:
        names = [n for n, part in zip(PROD.names, PROD.parts) if part != "body"]
        case = _without(case, names)
    return case


def _without(case, names):
    """The case with ``names`` absent for the whole take (their points removed)."""
    gone = [PROD.names.index(n) for n in names]
    pos = case.capture.positions.copy()
    hit = np.isin(case.truth, gone)
    pos[hit] = np.nan
    truth = np.where(hit, -2, case.truth)
    from dataclasses import replace
    return Case(replace(case.capture, positions=pos), truth)


def _body_accuracy(labels, truth):
    body = np.isin(truth, [i for i, p in enumerate(PROD.parts) if p == "body"])
    return float(np.mean(labels[body] == truth[body]))


@needs_models
def test_a_take_without_finger_markers_is_labelled_by_the_body_network():
    case = _take(2003, fingers=False)
    assert not L.finger_markers_present(case.capture.positions, PROD)
    auto = L.label_capture(case.capture, PROD)
    forced = L.label_capture(case.capture, PROD, hands=True)  # what ran before: the hand networks
    assert auto.hands is False and forced.hands is True
    finger = np.isin(auto.labels, [i for i, p in enumerate(PROD.parts) if p != "body"])
    assert not finger.any() and (auto.parts[np.isfinite(case.capture.positions).all(2)] == 0).all()
    assert _body_accuracy(auto.labels, case.truth) > 0.99
    assert _body_accuracy(auto.labels, case.truth) > _body_accuracy(forced.labels, case.truth) + 0.01


@needs_models
def test_a_take_with_finger_markers_is_labelled_as_before():
    case = _take(2004, frames=60)
    assert L.finger_markers_present(case.capture.positions, PROD)
    auto = L.label_capture(case.capture, PROD, per_frame=True)
    forced = L.label_capture(case.capture, PROD, per_frame=True, hands=True)
    assert auto.hands is True
    np.testing.assert_array_equal(auto.labels, forced.labels)
    np.testing.assert_array_equal(auto.scores.array(), forced.scores.array())


def test_layouts_without_hand_networks_are_never_fingerless():
    cmu = load_layout("cmu41")
    assert L.finger_markers_present(np.full((5, 3, 3), np.nan, np.float32), cmu)


def test_hands_must_be_auto_true_or_false():
    case = _take(2005, frames=4)
    for bad in ("yes", 1, None):
        with pytest.raises(RomoError, match="hands must be"):
            L.label_capture(case.capture, PROD, hands=bad)


def test_the_report_says_the_hands_were_not_labelled():
    case = _take(2006, frames=4)
    lines = take_warnings("take.c3d", case.capture, [], PROD, hands=False)
    assert any("no finger markers" in line for line in lines)
    assert not any("finger" in line for line in take_warnings("take.c3d", case.capture, [], PROD))
