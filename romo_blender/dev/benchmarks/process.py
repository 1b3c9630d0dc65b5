"""``process`` of the bundled sample take, wall clock of the whole command in a fresh
Python (start, imports, models, labelled C3D + BVH + quality picture + report; no .blend):
``sample_process_s`` with the networks run as onnx_sessions.current() says, and
``sample_process_today_s`` with today's path (onnx_sessions.TODAY), alternating,
``--repeats`` times each (the best of each kept)."""

import os
import subprocess
import sys
import tempfile

from ...constants import REPO_ROOT
from .pipeline import best_times

SAMPLE = os.path.join(REPO_ROOT, "samples", "sample_production.c3d")
# the command's own entry point, its networks run as CONFIG says
SCRIPT = ("import sys\nfrom romo_blender import onnx_sessions as O\nfrom romo_blender.cli import main\n"
          "with O.using(getattr(O, sys.argv[1])):\n    code = main(sys.argv[2:])\nsys.exit(code)")


def process_job(config_name: str, out: str):
    cmd = [sys.executable, "-c", SCRIPT, config_name, "process", SAMPLE, "-o", out]

    def job():
        subprocess.run(cmd, cwd=REPO_ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return job


def run(report: dict, args) -> None:
    with tempfile.TemporaryDirectory(prefix="romo_bench_process_") as out:
        s = best_times({"today": process_job("TODAY", os.path.join(out, "today")),
                        "default": process_job("DEFAULT", os.path.join(out, "default"))},
                       int(getattr(args, "repeats", 2)))
    report["sample_process_s"], report["sample_process_today_s"] = s["default"], s["today"]
    report["sample_process_speedup"] = s["today"] / s["default"]
