"""Training of the labelling networks (torch). Never imported by the add-on at run time
and left out of the extension zip; the add-on runs the exported ONNX models."""
