"""Dev runs' scratch folders go when the process ends (a left-over bpy user folder is ~150 MB)."""

import os
import subprocess
import sys

from conftest import ROOT


def test_scratch_dir_is_removed_at_exit():
    code = ("from romo_blender.dev.scratch import scratch_dir; import os; d = scratch_dir('romo_scratch_test_'); "
            "open(os.path.join(d, 'f'), 'w').write('x'); os.makedirs(os.path.join(d, 'sub')); print(d)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    folder = out.stdout.strip()
    assert folder and os.path.basename(folder).startswith("romo_scratch_test_")
    assert not os.path.exists(folder)


def test_the_suite_keeps_its_temp_files_in_its_own_scratch_folder():
    import tempfile
    assert os.path.basename(os.path.dirname(tempfile.gettempdir())).startswith("romo_test_")
