"""Per-scene RoMo settings (saved in the .blend), mapped one to one onto the core's
parameter dataclasses, and the add-on preferences holding their defaults."""

import bpy
from bl_operators.presets import AddPresetBase
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..romo_blender.body.layouts import available_layouts, layout_summary, load_layout
from ..romo_blender.errors import RomoError
from ..romo_blender.labelling.labelled_take import DEFAULT_NULL_THRESHOLD
from ..romo_blender.solving.params import SolveParams
from ..romo_blender.tracking.tracklets import TrackletParams

_DEFAULTS = TrackletParams()
_SOLVE = SolveParams()


# Blender keeps only pointers to a dynamic enum's strings: they must outlive the callback.
_LAYOUT_ITEMS = []


def _layout_items(_self, _context):
    if not _LAYOUT_ITEMS:
        for name in available_layouts():
            count, description = layout_summary(name)
            _LAYOUT_ITEMS.append((name, f"{name} ({count} markers)", description))
        _LAYOUT_ITEMS.append(("CUSTOM", "Custom file", "A layout TOML file of your own (see the README)"))
    return _LAYOUT_ITEMS


_PLACEMENT_ITEMS = {}  # layout name -> its enum items (kept alive, as the layouts')


def _placement_items(self, _context):
    """Auto, Shipped and the layout's placement variants (models/variants/)."""
    from ..romo_blender.labelling.placement_variants import variants_for
    try:
        name = self.layout_name()
    except RomoError:
        name = ""
    if name not in _PLACEMENT_ITEMS:  # drawn often: the layout file is read once
        try:
            found = variants_for(load_layout(name).name) if name else []
        except RomoError:
            found = []
        _PLACEMENT_ITEMS[name] = [
            ("auto", "Auto", "A placement variant of the layout's networks labels the take where its points fit "
                             "it clearly better (the report says which labelled it); else the shipped networks"),
            ("shipped", "Shipped", "The layout's shipped networks label every take")] + [
            (v.name, v.name.capitalize(), v.about or f"The '{v.name}' placement variant labels every take")
            for v in found]
    return _PLACEMENT_ITEMS[name]


class RomoLabelItem(bpy.types.PropertyGroup):
    """One row of the label list (written by the label and fix operators)."""

    present: FloatProperty(name="Present", subtype="PERCENTAGE", min=0, max=100,
                           description="Share of the take's frames where this marker was found")
    confidence: FloatProperty(name="Confidence", min=0, max=1, subtype="FACTOR",
                              description="Mean labelling confidence where found")
    problems: IntProperty(name="Problems", description="Stretches with a gap or low confidence")


def _layout_changed(self, _context):
    """A layout's models come with their own tracklet thresholds: load them on a change."""
    from ..romo_blender.labelling.networks import tracklet_defaults
    try:
        p = tracklet_defaults(self.layout_name())
    except RomoError:
        return  # no usable layout yet (e.g. no custom file chosen): Label reports it
    for name in TRACKLET_SETTINGS:
        setattr(self, name, getattr(p, name))


class StepSettings:
    """The settings artists tune, shared by the scene (per take) and the preferences (defaults)."""

    layout: EnumProperty(name="Layout", items=_layout_items, update=_layout_changed,
                         description="Marker layout (and its trained models) of this capture; "
                                     "choosing one loads its models' tracklet thresholds")
    layout_file: StringProperty(name="Layout File", subtype="FILE_PATH", update=_layout_changed,
                                description="Custom layout TOML, used when Layout is 'Custom file'")
    lambda_fet: FloatProperty(
        name="Feature Weight", default=_DEFAULTS.lambda_fet, min=0.0, soft_max=2.0, unit="LENGTH",
        description="lambda_fet (m): how much network feature dissimilarity counts against "
                    "joining two points into one trajectory; 0 uses positions only")
    th_pos: FloatProperty(
        name="Max Step", default=_DEFAULTS.th_pos, min=0.001, soft_max=0.5, unit="LENGTH",
        description="th_pos (m per 120 Hz frame): a point moving further than this between "
                    "frames starts a new trajectory; scaled for other frame rates")
    th_fet: FloatProperty(
        name="Max Feature Distance", default=_DEFAULTS.th_fet, min=0.0, max=2.0,
        description="th_fet (cosine distance 0-2): points less alike than this are never joined")
    q: FloatProperty(
        name="Vote Norm q", default=_DEFAULTS.q, min=0.0, soft_max=4.0,
        description="L-q norm of per-frame confidences over a trajectory: 0 = majority vote, "
                    "1 = sum of confidences, higher trusts confident frames more")
    window: IntProperty(
        name="Bridge Gaps", default=_DEFAULTS.window, min=1, soft_max=30,
        description="Largest gap (120 Hz frames) one trajectory may jump over; 1 = adjacent frames only")
    motion: BoolProperty(
        name="Follow Motion", default=_DEFAULTS.motion,
        description="Join points across frames by where their labelled neighbours' steps say they go "
                    "(constant velocity): fast hands keep their markers apart")
    rigid: BoolProperty(
        name="Rigid Check", default=_DEFAULTS.rigid,
        description="After labelling, check each label against markers that keep their distance over "
                    "the take (same segment): off ones are released, unlabelled points that fit a "
                    "missing label take it")
    rigid_release: FloatProperty(
        name="Release Above", default=_DEFAULTS.rigid_release, min=0.001, soft_max=0.05, unit="LENGTH",
        description="Rigid check: a label whose point misses its partners' distances by more than this "
                    "(median) is released")
    rigid_accept: FloatProperty(
        name="Accept Below", default=_DEFAULTS.rigid_accept, min=0.001, soft_max=0.03, unit="LENGTH",
        description="Rigid check: an unlabelled point takes a missing label when it misses that label's "
                    "partners' distances by less than this")
    take_check: BoolProperty(
        name="Take Check", default=_DEFAULTS.take_check,
        description="After labelling, look for two labels swapped for the whole take (a thigh marker "
                    "taken for the knee, one left/right pair exchanged) against the layout's anatomy, "
                    "and swap them back; the report names every swap (Ctrl+Z undoes it)")
    absent_check: BoolProperty(
        name="Absent Check", default=_DEFAULTS.absent_check,
        description="After labelling, give a label no point carries in the whole take (a reduced marker "
                    "set) the points of a neighbouring label that fit its place better (a knee marker "
                    "taken for the missing shank marker); the report names every move (Ctrl+Z undoes it)")
    empty_fill: BoolProperty(
        name="Fill Empty Labels", default=_DEFAULTS.empty_fill,
        description="After labelling, give a body label no point carries the unlabelled trajectory that keeps "
                    "its distances to the label's segment partners and that the networks back (another lab's "
                    "hand marker left unlabelled among the fingers); the report names every fill (Ctrl+Z undoes it)")
    segment_check: BoolProperty(
        name="Segment Check", default=_DEFAULTS.segment_check,
        description="After labelling, exchange two neighbouring markers on adjacent segments (the elbow's "
                    "upper-arm and forearm markers) whose labels each move with the other's segment for the whole "
                    "take; the report names every swap (Ctrl+Z undoes it)")
    take_check_threshold: FloatProperty(
        name="Swap Above", default=_DEFAULTS.take_check_threshold, min=0.05, max=1.0, subtype="FACTOR",
        description="Take check: how clearly (0-1) the take's marker distances must contradict the "
                    "layout's before two labels are swapped")
    null_threshold: FloatProperty(
        name="Null Below", default=DEFAULT_NULL_THRESHOLD, min=0.0, max=1.0, subtype="FACTOR",
        description="A point whose best label confidence is below this stays unlabelled")
    max_fill_gap: IntProperty(
        name="Max Fill Gap", default=_SOLVE.max_fill_gap, min=0, soft_max=600,
        description="Gaps longer than this many frames are left open instead of filled before solving")
    outlier_distance: FloatProperty(
        name="Outlier Distance", default=_SOLVE.outlier_distance, min=0.0, soft_max=0.3, unit="LENGTH",
        description="A labelled marker further than this from where the solved skeleton puts it is taken "
                    "for a mislabel: the solve leaves it out and solves its frames again (0 = off)")
    repair_flips: BoolProperty(
        name="Repair Flips", default=_SOLVE.repair_flips,
        description="Replace short rotation flips of the per-frame solve (a joint turning faster than "
                    "2400 deg/s and back within 0.35 s) by interpolating their neighbours, then fit to the markers")
    finger_hinges: BoolProperty(
        name="Finger Hinges", default=_SOLVE.finger_hinges,
        description="Finger joints turn only as hands do: knuckles bend and spread without turning about "
                    "the bone, the middle and end joints are hinges (for clean hand data: on noisy hands "
                    "the hinged fingers jump more often)")
    finger_limits: BoolProperty(
        name="Finger Limits", default=_SOLVE.finger_limits,
        description="Keep the fingers' joints within how far fingers bend: no finger bent backwards or "
                    "sideways where its two markers cannot tell (the thumbs are left free)")
    finger_coupling: BoolProperty(
        name="Finger Coupling", default=_SOLVE.finger_coupling,
        description="Bend each finger's end joint with its middle joint (about two thirds of its angle, as "
                    "free fingers move) where its markers leave it loose (the thumbs are left free)")

    def layout_name(self) -> str:
        if self.layout == "CUSTOM":
            if not self.layout_file:
                raise RomoError("Layout is 'Custom file' but no layout file is set")
            return bpy.path.abspath(self.layout_file)
        return self.layout


# Names copied from the preferences into a scene by "Reset to Defaults".
TRACKLET_SETTINGS = ("lambda_fet", "th_pos", "th_fet", "q", "window", "motion",
                     "rigid", "rigid_release", "rigid_accept", "take_check", "take_check_threshold",
                     "absent_check", "empty_fill", "segment_check")
SOLVE_SETTINGS = ("max_fill_gap", "repair_flips", "finger_hinges", "finger_limits", "finger_coupling",
                  "outlier_distance")  # SolveParams fields
STEP_SETTINGS = ("layout", "layout_file") + TRACKLET_SETTINGS + ("null_threshold",) + SOLVE_SETTINGS


class RomoSettings(StepSettings, bpy.types.PropertyGroup):
    subject_file: StringProperty(
        name="Subject", subtype="FILE_PATH",
        description="A calibrated performer (subject file, .json, from Calibrate from this take): Solve uses its "
                    "bone lengths and marker offsets and fits the poses to them; empty: each take is measured on its own")
    placement: EnumProperty(
        name="Placement", items=_placement_items,
        description="Which networks label and solve the take: Auto chooses a placement variant (networks trained "
                    "for another lab's placement of the layout's markers) where the take fits it clearly better")
    rom_take: BoolProperty(
        name="ROM Take", default=False,
        description="The take is a range-of-motion take (to calibrate a subject from): where a placement variant "
                    "labels it, the variant's ROM networks do (trained on ROM poses)")
    label_items: bpy.props.CollectionProperty(type=RomoLabelItem)
    label_index: IntProperty(name="Label", default=0, min=0)
    quick_label_index: IntProperty(
        name="Quick Label", default=0, min=0,
        description="Quick-label mode: the label the next click assigns (advances after each)")

    def tracklet_params(self) -> TrackletParams:
        params = TrackletParams(**{name: getattr(self, name) for name in TRACKLET_SETTINGS})
        params.check()
        return params

    def solve_params(self) -> SolveParams:
        return SolveParams(**{name: getattr(self, name) for name in SOLVE_SETTINGS})


def addon_package() -> str:
    return __package__.rpartition(".")[0]  # bl_ext.<repo>.romo


class RomoPreferences(StepSettings, bpy.types.AddonPreferences):
    bl_idname = addon_package()

    def draw(self, context):
        col = self.layout.column()
        col.label(text="Defaults for new scenes (the sidebar's Reset to Defaults applies them):")
        for name in STEP_SETTINGS:
            col.prop(self, name)


def preferences(context):
    addon = context.preferences.addons.get(addon_package())
    return addon.preferences if addon else None


class ROMO_OT_reset_settings(bpy.types.Operator):
    """Set this scene's RoMo settings to the defaults from the add-on preferences"""

    bl_idname = "romo.reset_settings"
    bl_label = "Reset to Defaults"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        prefs = preferences(context)
        if prefs is None:
            self.report({"ERROR"}, "RoMo add-on preferences are not available")
            return {"CANCELLED"}
        for name in STEP_SETTINGS:
            setattr(context.scene.romo, name, getattr(prefs, name))
        return {"FINISHED"}


class ROMO_OT_settings_preset_add(AddPresetBase, bpy.types.Operator):
    """Save or remove a preset of the RoMo step settings"""

    bl_idname = "romo.settings_preset_add"
    bl_label = "Add RoMo Settings Preset"
    preset_menu = "ROMO_MT_settings_presets"
    preset_defines = ["settings = bpy.context.scene.romo"]
    preset_values = [f"settings.{name}" for name in STEP_SETTINGS]
    preset_subdir = "romo/settings"


CLASSES = (RomoLabelItem, RomoSettings, RomoPreferences, ROMO_OT_reset_settings, ROMO_OT_settings_preset_add)


def register_props():
    bpy.types.Scene.romo = bpy.props.PointerProperty(type=RomoSettings)


def unregister_props():
    del bpy.types.Scene.romo
