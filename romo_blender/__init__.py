"""RoMo core: C3D in, labels and a solved skeleton out, without Blender (numpy, onnxruntime).

``romo_blender.label(capture, layout)`` labels a capture through tracklets (the issue's
entry point; ``per_frame=True`` for the networks' per-frame labels). It is resolved on first
use so that importing a submodule (the C3D reader, say) does not load onnxruntime.
"""


def __getattr__(name):
    if name == "label":
        from .labelling.networks import label
        return label
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
