"""Values every stage agrees on, defined once: where the data folders are, the frame rate
per-frame thresholds are given at, and the confidence below which a label is unsure."""

import os

PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
REPO_ROOT = os.path.dirname(PACKAGE_DIR)  # the extension root (a checkout or the installed add-on)
MODEL_DIR = os.path.join(REPO_ROOT, "models")  # shipped ONNX networks and their cards
LAYOUT_DIR = os.path.join(PACKAGE_DIR, "body", "layouts")  # bundled marker layouts (TOML)
SHARED_DATA = os.path.join(os.path.dirname(REPO_ROOT), "shared", "data")  # real captures beside a checkout

# Hz at which per-frame thresholds (tracklet steps and gaps, turn speeds, smoothing) are given;
# other rates are scaled to it.
REFERENCE_RATE = 120.0
# A label less confident than this is "unsure": reports colour it, the label list counts it
# as a problem, the review jumps to it.
UNSURE = 0.5
