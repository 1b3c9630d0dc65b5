"""The model of a person every stage shares. In: a layout name or TOML file, heights and
proportions. Out: the template skeleton (joints, limits, anatomical axes), marker layouts,
subjects with their markers placed, rotation and quaternion maths, and the Blender rig's
bone frames."""
