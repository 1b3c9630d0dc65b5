"""Scratch folders for dev runs (tests, benches, checks) that are removed when the process ends.

Each bpy test session installs a copy of the extension (~150 MB) into its private user folder;
left behind, repeated runs filled the CI disk ("No space left on device").
"""

import atexit
import shutil
import tempfile


def scratch_dir(prefix: str) -> str:
    """A new temporary folder, deleted with its contents at interpreter exit."""
    folder = tempfile.mkdtemp(prefix=prefix)
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder
