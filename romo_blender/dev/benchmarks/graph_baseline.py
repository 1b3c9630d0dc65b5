"""The labelling networks as exported before the log-softmax Sinkhorn (issue 21), for the
bench's baseline: the same weights in the logsumexp graph, read from the git history (the
models' cards mark the re-exported ones). Outside a git checkout there is no baseline."""

import json
import os
import subprocess
from typing import Optional

from ...constants import MODEL_DIR, REPO_ROOT
from ..scratch import scratch_dir

BEFORE = "29ddfba"  # the last commit whose LabelNet models ran logsumexps


def previous_graphs(folder: Optional[str] = None) -> Optional[str]:
    """A folder holding the re-exported models' earlier ONNX files, or None where git or the
    commit is not at hand (an installed extension, a shallow clone)."""
    names = []
    for card in sorted(os.listdir(MODEL_DIR)):
        if card.endswith(".json"):
            with open(os.path.join(MODEL_DIR, card)) as fh:
                if "reexported" in json.load(fh):
                    names.append(card[:-len(".json")] + ".onnx")
    folder = folder or scratch_dir("romo_graphs_before_")
    for name in names:
        try:
            data = subprocess.run(["git", "-C", REPO_ROOT, "show", f"{BEFORE}:models/{name}"],
                                  capture_output=True, check=True, timeout=60).stdout
        except (OSError, subprocess.SubprocessError):
            return None
        with open(os.path.join(folder, name), "wb") as fh:
            fh.write(data)
    return folder if names else None
