"""``bench``: speed and memory of each stage, against a baseline in the same run."""

import importlib
import json
import resource
import sys

from ..errors import stdout_to_stderr

HELP = "measure speed and peak memory of each stage (prints a table, or JSON)"

# Each stage has a module in romo_blender.dev.benchmarks with run(report, args).
STAGES = ["take_import", "synth", "tracklets", "pipeline", "process", "report"]
MODULES = {"synth": "batches"}  # a stage's module in romo_blender.dev.benchmarks, where not its name


def add_arguments(p):
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--only", nargs="+", choices=STAGES, help="run only these stages")
    p.add_argument("--minutes", type=float, default=5.0, help="length of the generated take (import and report stages)")
    p.add_argument("--points", type=int, default=80, help="points per frame of the generated take")
    p.add_argument("--naive-points", type=int, default=1, help="points the naive keyframe_insert import runs on")
    p.add_argument("--tracklet-frames", type=int, default=72000, help="frames of the tracklet stage's take")
    p.add_argument("--pipeline-frames", type=int, default=2400, help="frames of the label/solve/bake take")
    p.add_argument("--repeats", type=int, default=2,
                   help="runs of each path timed against today's (pipeline and process stages; the best kept)")


def peak_mb() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def run(args) -> int:
    report = {}
    with stdout_to_stderr():  # Blender's report lines must not mix with the table / JSON
        for name in args.only or STAGES:
            mod = importlib.import_module(f"..dev.benchmarks.{MODULES.get(name, name)}", __package__)
            print(f"running {name} ...", file=sys.stderr)
            mod.run(report, args)
    report["peak_mb"] = peak_mb()
    if args.json:
        print(json.dumps(report))
    else:
        from .eval import print_metrics
        print_metrics(report)
    return 0
