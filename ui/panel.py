"""The RoMo sidebar tab in the 3D viewport: the steps in order."""

import bpy


class ROMO_PT_main(bpy.types.Panel):
    bl_label = "RoMo"
    bl_idname = "ROMO_PT_main"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "RoMo"

    def draw(self, context):
        layout = self.layout
        box = layout.box()
        box.label(text="1. Import", icon="IMPORT")
        box.operator("romo.import_c3d", text="Import C3D...")
        takes = [c for c in bpy.data.collections if "romo_source" in c]
        for coll in takes:
            row = box.row()
            row.label(text=coll.name, icon="OUTLINER_COLLECTION")
            row.label(text=f"{len(coll.objects)} pts, {coll.get('romo_frame_rate', 0):g} Hz")


CLASSES = (ROMO_PT_main,)
