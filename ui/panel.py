"""The RoMo sidebar tab in the 3D viewport: the steps in order, one sub-panel each.

Panels only draw settings and call operators; a step whose operator is not
available in this build is shown greyed out with a note instead of a button.
"""

import bpy


def takes():
    return [c for c in bpy.data.collections if "romo_source" in c]


def take_swaps(context) -> list:
    """The active take's take-check swaps (the Label step stores them), [] when none."""
    import json
    take = active_take(context)
    try:
        return json.loads(take.get("romo_take_swaps", "[]")) if take is not None else []
    except (ValueError, TypeError):
        return []


def active_take(context):
    """The take the user means (take_store.take_collection), None when the file has none."""
    from ..operators.take_store import take_collection
    from ..romo_blender.errors import RomoError
    try:
        return take_collection(context)
    except RomoError:
        return None


def step_button(layout, idname, text, icon="NONE"):
    module, name = idname.split(".", 1)
    cls_name = f"{module.upper()}_OT_{name}"
    row = layout.row()
    if hasattr(bpy.types, cls_name):
        return row.operator(idname, text=text, icon=icon)
    row.enabled = False
    row.label(text=f"{text} (not available: enable it or wait for this build)", icon=icon)
    return None


class RomoPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "RoMo"


class ROMO_MT_settings_presets(bpy.types.Menu):
    bl_label = "RoMo Presets"
    preset_subdir = "romo/settings"
    preset_operator = "script.execute_preset"
    draw = bpy.types.Menu.draw_preset


class ROMO_PT_main(RomoPanel, bpy.types.Panel):
    bl_label = "RoMo"
    bl_idname = "ROMO_PT_main"

    def draw_header_preset(self, context):
        row = self.layout.row(align=True)
        row.menu("ROMO_MT_settings_presets", text=ROMO_MT_settings_presets.bl_label)
        row.operator("romo.settings_preset_add", text="", icon="ADD")
        row.operator("romo.settings_preset_add", text="", icon="REMOVE").remove_active = True

    def draw(self, context):
        settings = context.scene.romo
        self.layout.operator("romo.reset_settings", icon="LOOP_BACK")
        col = self.layout.column()
        col.prop(settings, "layout")
        if settings.layout == "CUSTOM":
            col.prop(settings, "layout_file", text="")


class ROMO_PT_import(RomoPanel, bpy.types.Panel):
    bl_label = "1. Import"
    bl_parent_id = "ROMO_PT_main"

    def draw(self, context):
        layout = self.layout
        layout.operator("romo.import_c3d", text="Import C3D...", icon="IMPORT")
        for coll in takes():
            row = layout.row()
            row.label(text=coll.name, icon="OUTLINER_COLLECTION")
            row.label(text=f"{len(coll.all_objects)} objects, {coll.get('romo_frame_rate', 0):g} Hz")


class ROMO_PT_label(RomoPanel, bpy.types.Panel):
    bl_label = "2. Label"
    bl_parent_id = "ROMO_PT_main"

    def draw(self, context):
        settings = context.scene.romo
        col = self.layout.column(align=True)
        for name in ("lambda_fet", "th_pos", "th_fet", "q", "window", "motion", "null_threshold"):
            col.prop(settings, name)
        col = self.layout.column(align=True)
        col.prop(settings, "rigid")
        sub = col.column(align=True)
        sub.active = settings.rigid
        sub.prop(settings, "rigid_release")
        sub.prop(settings, "rigid_accept")
        col = self.layout.column(align=True)
        col.prop(settings, "absent_check")
        col.prop(settings, "empty_fill")
        col.prop(settings, "segment_check")
        col.prop(settings, "take_check")
        sub = col.column(align=True)
        sub.active = settings.take_check
        sub.prop(settings, "take_check_threshold")
        self.layout.prop(settings, "placement")
        self.layout.prop(settings, "rom_take")
        step_button(self.layout, "romo.label", "Label", "GROUP_VERTEX")


class ROMO_UL_labels(bpy.types.UIList):
    """Layout markers with how present and how sure they are."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.label(text=item.name, icon="ERROR" if item.problems else "CHECKMARK")
        row.label(text=f"{item.present:.1f}%")
        row.label(text=f"{item.confidence:.2f}")
        row.label(text=str(item.problems))


class ROMO_PT_review(RomoPanel, bpy.types.Panel):
    bl_label = "3. Review & Fix"
    bl_parent_id = "ROMO_PT_main"

    def draw(self, context):
        settings = context.scene.romo
        layout = self.layout
        header = layout.row()
        for text in ("Label", "Present", "Conf.", "Problems"):
            header.label(text=text)
        swaps = take_swaps(context)
        if swaps:  # the take-level suspicions come first: each one moved every frame of two labels
            box = layout.box()
            box.label(text="Take-level checks (whole take):", icon="ERROR")
            for swap in swaps:
                if swap.get("kind") == "absent":  # b's points given to a, which no point carried
                    box.label(text=f"{swap['b']} -> {swap['a']}  (absent label, fit {swap['agreement']:+.2f})")
                elif swap.get("kind") == "filled":  # unlabelled points given to a, which none carried
                    box.label(text=f"unlabelled -> {swap['a']}  ({swap.get('frames', 0)} frames filled)")
                elif swap.get("kind") == "contested":  # a's holder off a's segment: a given to the trajectory on it
                    box.label(text=f"unlabelled -> {swap['a']}  ({swap.get('frames', 0)} frames, holder unlabelled)")
                else:
                    box.label(text=f"{swap['a']} <-> {swap['b']}  (agreement {swap['agreement']:+.2f})")
        take = active_take(context)
        if take is not None and take.get("romo_placement"):  # another lab's placement: its networks labelled it
            layout.label(text="Placement variant networks labelled this take (see the report)", icon="INFO")
        layout.template_list("ROMO_UL_labels", "", settings, "label_items", settings, "label_index", rows=6)
        layout.operator("romo.next_problem", icon="FORWARD")
        col = layout.column(align=True)
        if settings.label_items:
            name = settings.label_items[min(settings.label_index, len(settings.label_items) - 1)].name
            row = col.row(align=True)
            for mode, icon in (("BACKWARD", "TRIA_LEFT"), ("WHOLE", "RESTRICT_SELECT_OFF"),
                               ("FORWARD", "TRIA_RIGHT")):
                op = row.operator("romo.assign_label", text=mode.title(), icon=icon)
                op.label, op.mode = name, mode
            col.label(text=f"assigns '{name}' to the active marker")
        row = col.row(align=True)
        row.operator("romo.swap_labels", icon="UV_SYNC_SELECT")
        row.operator("romo.unlabel", icon="X")
        row = col.row(align=True)
        row.operator("romo.quick_label", icon="EYEDROPPER")
        row.prop(settings, "quick_label_index", text="")
        step_button(layout, "romo.relabel", "Re-label with my fixes", "FILE_REFRESH")
        layout.operator("romo.show_report", icon="IMAGE_DATA")


class ROMO_PT_solve(RomoPanel, bpy.types.Panel):
    bl_label = "4. Solve"
    bl_parent_id = "ROMO_PT_main"

    def draw(self, context):
        self.layout.prop(context.scene.romo, "max_fill_gap")
        self.layout.prop(context.scene.romo, "repair_flips")
        self.layout.prop(context.scene.romo, "finger_hinges")
        self.layout.prop(context.scene.romo, "finger_limits")
        self.layout.prop(context.scene.romo, "finger_coupling")
        self.layout.prop(context.scene.romo, "outlier_distance")
        self.layout.prop(context.scene.romo, "subject_file")
        step_button(self.layout, "romo.calibrate_subject", "Calibrate from this take...", "OUTLINER_OB_ARMATURE")
        step_button(self.layout, "romo.solve", "Solve", "ARMATURE_DATA")


class ROMO_PT_export(RomoPanel, bpy.types.Panel):
    bl_label = "5. Export"
    bl_parent_id = "ROMO_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        step_button(self.layout, "romo.export_c3d", "Labelled C3D...", "EXPORT")
        step_button(self.layout, "export_anim.bvh", "BVH...", "EXPORT")
        op = step_button(self.layout, "export_scene.fbx", "FBX (selected armature)...", "EXPORT")
        if op is not None:  # the armature's own action, not every marker action of the take
            op.use_selection, op.bake_anim_use_all_actions, op.bake_anim_use_nla_strips = True, False, False
            op.add_leaf_bones = False


CLASSES = (ROMO_MT_settings_presets, ROMO_UL_labels, ROMO_PT_main, ROMO_PT_import, ROMO_PT_label, ROMO_PT_review, ROMO_PT_solve, ROMO_PT_export)
