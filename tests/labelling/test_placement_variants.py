"""Placement variants: another lab's placement of a layout is labelled by the networks trained
for it, chosen per take by the probe fit; a studio-placed take keeps the shipped networks
(and exactly their labels)."""

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from conftest import studio_placed
from romo_blender.body.layouts import load_layout
from romo_blender.constants import MODEL_DIR
from romo_blender.errors import RomoError
from romo_blender.labelling import networks as L
from romo_blender.labelling import placement_variants as V
from romo_blender.synth.takes import generate_take

PROD = load_layout("production")
needs_variant = pytest.mark.skipif(
    not V.variants_for("production"), reason="models/variants/ has no production variant")


def _variant_dir(root, name, layouts, gain=0.01, text=None):
    d = os.path.join(root, V.VARIANTS, name)
    os.makedirs(d)
    with open(os.path.join(d, "variant.json"), "w") as f:
        f.write(text if text is not None else json.dumps({"layouts": layouts, "fit_gain": gain}))
    return d


def test_variants_are_found_per_layout_and_a_bad_card_is_named(tmp_path):
    _variant_dir(str(tmp_path), "b", ["production"], 0.02)
    _variant_dir(str(tmp_path), "a", ["production", "cmu41"])
    _variant_dir(str(tmp_path), "c", ["pig"])
    found = V.variants_for("production", str(tmp_path))
    assert [v.name for v in found] == ["a", "b"] and found[1].fit_gain == 0.02
    assert V.variants_for("frontwaist", str(tmp_path)) == []
    assert V.variants_for("production", str(tmp_path / "nowhere")) == []
    _variant_dir(str(tmp_path), "d", [], text="{not json")
    with pytest.raises(RomoError, match="bad placement variant card") as err:
        V.variants_for("production", str(tmp_path))
    assert "variant.json" in str(err.value)


def test_unknown_variant_names_the_ones_there_are(tmp_path):
    _variant_dir(str(tmp_path), "wide", ["production"])
    assert V.variant_named("shipped", "production", str(tmp_path)) is None
    assert V.variant_named("wide", "production", str(tmp_path)).name == "wide"
    with pytest.raises(RomoError, match="no placement variant 'narrow'.*shipped, wide"):
        V.variant_named("narrow", "production", str(tmp_path))


def test_a_variant_is_chosen_only_past_its_gain_and_the_best_margin_wins():
    a, b = V.Variant("a", "A", 0.015), V.Variant("b", "B", 0.05)
    fits = {None: 0.90, a: 0.91, b: 0.96}
    assert V.choose([a], fits.get).variant is None  # 0.01 gain: not enough
    assert V.choose([a, b], fits.get).variant == "b"  # 0.06 - 0.05 beats nothing else
    fits[a] = 0.93
    choice = V.choose([a, b], fits.get)  # a: 0.03 - 0.015 = 0.015 past its gain, b: 0.01
    assert choice.variant == "a" and choice.fits == {"shipped": 0.9, "a": 0.93, "b": 0.96}
    assert "'a' placement networks" in V.variant_note(choice)
    assert V.variant_note(V.choose([], fits.get)) == "" and V.variant_note(None) == ""
    assert V.placement_summary(choice) == {"networks": "a", "fits": choice.fits, "rom_networks": False}
    assert "'a' placement range-of-motion networks" in V.variant_note(replace(choice, rom=True))


def test_model_paths_search_the_variant_first_then_the_shipped_models(tmp_path):
    d = _variant_dir(str(tmp_path), "wide", ["production"])
    open(os.path.join(d, "production_body.json"), "w").close()
    dirs = V.with_variant(None, V.Variant("wide", d, 0.01))
    assert L.model_paths("production", "body", dirs)[1] == os.path.join(d, "production_body.json")
    assert L.model_paths("production", "seg", dirs)[1] == os.path.join(MODEL_DIR, "production_seg.json")
    assert V.with_variant("X", None) == ["X"]
    assert V.with_variant(None, V.Variant("wide", d, 0.01), rom=True) == dirs  # no rom/ folder: as any take
    assert V.rom_folder(V.Variant("wide", d, 0.01)) is None and V.rom_folder(None) is None
    rom = os.path.join(d, V.ROM)
    os.makedirs(rom)
    open(os.path.join(rom, "production_body.json"), "w").close()
    rom_dirs = V.with_variant(None, V.Variant("wide", d, 0.01), rom=True)
    assert rom_dirs == [rom] + dirs and V.with_variant(None, None, rom=True) == [MODEL_DIR]
    assert L.model_paths("production", "body", rom_dirs)[1] == os.path.join(rom, "production_body.json")
    assert L.model_paths("production", "seg", rom_dirs)[1] == os.path.join(MODEL_DIR, "production_seg.json")
    labelled = V.Choice("wide", {}, rom_ready=True)
    assert "tick ROM Take" in V.rom_hint(labelled)  # a ROM would label better as one
    assert V.rom_hint(V.Choice("wide", {}, rom=True, rom_ready=True)) == ""
    assert V.rom_hint(V.Choice(None, {})) == "" and V.rom_hint(None) == ""
    assert V.rom_hint(V.Choice("narrow", {})) == ""  # no rom/ folder: nothing better to say


@needs_variant
def test_the_bench_baseline_never_replaces_a_variant_network():
    from romo_blender import onnx_sessions as O
    variant = V.variants_for("production")[0]
    path = os.path.join(variant.folder, "production_body.onnx")
    assert not O._shipped(path) and O._shipped(os.path.join(MODEL_DIR, "production_body.onnx"))


def _labelled(layout, seed, placement):
    take = generate_take(layout, n_frames=90, seed=seed, noise="production")
    truth = take.truth["point_marker"]
    result = L.label_capture(take.capture, PROD, per_frame=True, placement=placement)
    body = np.isin(truth, PROD.part_markers("body"))
    return result, float((result.labels[body] == truth[body]).mean())


@needs_variant
def test_another_labs_placement_is_labelled_by_its_variant_and_better():
    lab = replace(PROD, placement={**PROD.placement, "probability": 1.0})
    auto, acc_auto = _labelled(lab, 71, "auto")
    shipped, acc_shipped = _labelled(lab, 71, "shipped")
    assert auto.placement.variant == "wide" and shipped.placement.variant is None
    assert auto.placement.fits["wide"] - auto.placement.fits["shipped"] > V.variants_for("production")[0].fit_gain
    assert acc_auto > acc_shipped + 0.01, (acc_auto, acc_shipped)


@needs_variant
def test_a_studio_placed_take_keeps_the_shipped_networks_labels():
    auto, _ = _labelled(studio_placed(PROD), 72, "auto")
    shipped, _ = _labelled(studio_placed(PROD), 72, "shipped")
    assert auto.placement.variant is None and set(auto.placement.fits) == {"shipped", "wide"}
    np.testing.assert_array_equal(auto.labels, shipped.labels)
    np.testing.assert_array_equal(auto.scores.array(), shipped.scores.array())


def test_a_layout_without_variants_says_nothing():
    take = generate_take(load_layout("cmu41"), n_frames=30, seed=3, noise="production")
    assert L.label_capture(take.capture, "cmu41", per_frame=True).placement is None
    with pytest.raises(RomoError, match="no placement variant 'wide' for layout 'cmu41'"):
        L.label_capture(take.capture, "cmu41", per_frame=True, placement="wide")


needs_rom = pytest.mark.skipif(
    not any(V.rom_folder(v) for v in V.variants_for("production")), reason="no production variant has ROM networks")


@needs_rom
def test_a_rom_take_of_another_labs_placement_is_labelled_by_the_variants_rom_networks():
    from romo_blender.synth.rom import rom_take
    lab = replace(PROD, placement={**PROD.placement, "probability": 1.0})
    take = rom_take(lab, seed=73, seconds=2.0)
    rom = L.label_capture(take.capture, PROD, per_frame=True, rom=True)
    plain = L.label_capture(take.capture, PROD, per_frame=True)
    assert rom.placement.variant == plain.placement.variant == "wide"
    assert rom.placement.rom and not plain.placement.rom
    assert rom.placement.rom_ready and plain.placement.rom_ready  # the variant has ROM networks either way
    assert rom.placement.fits == plain.placement.fits  # the probe's choice is any take's
    wide = V.variants_for("production")[0]
    by_folders = L.label_capture(take.capture, PROD, per_frame=True, placement="shipped",
                                 model_dir=[V.rom_folder(wide), wide.folder, MODEL_DIR])
    np.testing.assert_array_equal(rom.scores.array(), by_folders.scores.array())
    assert not np.array_equal(rom.scores.array(), plain.scores.array())


@needs_rom
def test_a_studio_placed_rom_keeps_the_shipped_networks_labels():
    from romo_blender.synth.rom import rom_take
    take = rom_take(studio_placed(PROD), seed=74, seconds=2.0)
    rom = L.label_capture(take.capture, PROD, per_frame=True, rom=True)
    plain = L.label_capture(take.capture, PROD, per_frame=True)
    assert rom.placement.variant is None and not rom.placement.rom and not rom.placement.rom_ready
    np.testing.assert_array_equal(rom.scores.array(), plain.scores.array())
