"""Training of the labelling and solver networks (torch). Never imported by the add-on at run time
and left out of the extension zip; the add-on runs the exported ONNX models."""


def import_torch(threads: int):
    """torch on ``threads`` CPU threads, or a RomoError saying how to install it (the one guard
    of both training commands)."""
    from ..errors import RomoError
    try:
        import torch
    except ImportError:
        raise RomoError("training needs torch: pip install -r requirements-train.txt") from None
    torch.set_num_threads(max(1, threads))
    return torch
