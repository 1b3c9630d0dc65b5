"""Files in and out, no algorithm. In: C3D files, a take's arrays, solved motion. Out: a
Capture (float32 metres, Z up, NaN where missing), labelled C3D and BVH files, the take's
.npz cache, keyframe arrays for Blender, and the quality report (PNG timeline, JSON).

Named ``io`` inside the package only: modules here import the standard library's ``io``
(absolute import) unaffected."""
