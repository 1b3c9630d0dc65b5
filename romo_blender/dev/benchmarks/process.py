"""``process`` of the bundled sample take, wall clock of the whole command in a fresh
Python (start, imports of the compiled package, models, labelled C3D + BVH + quality picture +
report; no .blend):
``sample_process_s`` with the networks run as onnx_sessions.current() says, and
``sample_process_today_s`` with today's path (onnx_sessions.TODAY and the labelling graphs
before issue 21's re-export, graph_baseline), and ``sample_process_drawn_ranges_s``, the default
with the layout's stored distance ranges ignored (drawn from 300 generated subjects, as before
tracking/pair_range_table.py), alternating, ``--repeats`` times each (the best of each kept)."""

import os
import subprocess
import sys
import tempfile

from ...constants import REPO_ROOT
from .graph_baseline import previous_graphs
from .pipeline import best_times

SAMPLE = os.path.join(REPO_ROOT, "samples", "sample_production.c3d")
# the command's own entry point, its networks run as CONFIG says (from MODEL_DIR's files where given)
SCRIPT = ("import dataclasses, sys\nfrom romo_blender import onnx_sessions as O\nfrom romo_blender.cli import main\n"
          "config = dataclasses.replace(getattr(O, sys.argv[1]), model_dir=sys.argv[2] or None)\n"
          "with O.using(config):\n    code = main(sys.argv[3:])\nsys.exit(code)")


# the same, the stored ranges' folder pointed at one that holds none
DRAWN = ("from romo_blender.tracking import pair_range_table\n"
         "pair_range_table.TABLE_DIR = pair_range_table.TABLE_DIR + '_none'\n") + SCRIPT


def process_job(config_name: str, out: str, model_dir: str = "", script: str = SCRIPT):
    cmd = [sys.executable, "-c", script, config_name, model_dir, "process", SAMPLE, "-o", out]

    def job():
        subprocess.run(cmd, cwd=REPO_ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return job


def compiled() -> None:
    """The package's modules compiled to bytecode first (``__pycache__``), as every run of an
    installed copy after its first finds them: a process started with PYTHONDONTWRITEBYTECODE
    (this machine's environment sets it) would otherwise compile ~120 modules each time."""
    import compileall
    compileall.compile_dir(os.path.join(REPO_ROOT, "romo_blender"), quiet=1)


def run(report: dict, args) -> None:
    compiled()
    with tempfile.TemporaryDirectory(prefix="romo_bench_process_") as out:
        before = previous_graphs(out)  # today's path: the labelling graphs before issue 21's re-export
        s = best_times({"today": process_job("TODAY", os.path.join(out, "today"), before or ""),
                        "default": process_job("DEFAULT", os.path.join(out, "default")),
                        "drawn": process_job("DEFAULT", os.path.join(out, "drawn"), script=DRAWN)},
                       int(getattr(args, "repeats", 2)))
    report["sample_process_s"], report["sample_process_today_s"] = s["default"], s["today"]
    report["sample_process_drawn_ranges_s"] = s["drawn"]
    report["sample_process_speedup"] = s["today"] / s["default"]
