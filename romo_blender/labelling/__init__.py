"""Which marker each point is. In: a Capture and a layout. Out: labels and confidences per
raw column (ONNX networks per frame, the alignment's temporal check, then tracking/),
layout-order labelled markers, and the artist's label edits."""
