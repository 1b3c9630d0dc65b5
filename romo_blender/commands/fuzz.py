"""``fuzz SEED_DIR --n N --seed S``: damaged copies of C3D files, each read in a child process."""

import json
import sys

from ..dev.fuzz import KINDS, PROBLEMS, fuzz
from ..errors import RomoError

HELP = "read N damaged copies of the C3D files under SEED_DIR; count ok / error / crash / hang / traceback"


def add_arguments(p):
    p.add_argument("seed_dir", metavar="SEED_DIR", help="folder of .c3d files to mutate (searched recursively)")
    p.add_argument("--n", type=int, default=1000, help="number of mutants (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed: the same seed makes the same mutants")
    p.add_argument("--timeout", type=float, default=20.0, help="seconds a mutant may take before it counts as a hang")
    p.add_argument("--kinds", default=",".join(KINDS), help=f"mutation kinds, comma-separated ({', '.join(KINDS)})")
    p.add_argument("-j", "--jobs", type=int, default=2, help="mutants read at once")
    p.add_argument("--keep", metavar="DIR", help="copy mutants that crash, hang or raise a traceback here")


def run(args) -> int:
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise RomoError(f"unknown mutation kind {', '.join(bad) or '(none)'} (choose from {', '.join(KINDS)})")
    if args.n < 1 or args.jobs < 1 or not args.timeout > 0:
        raise RomoError("--n and -j must be at least 1 and --timeout positive")

    def progress(done, total, counts):
        if done % 100 == 0 or done == total:
            print(f"[{done}/{total}] " + " ".join(f"{k} {v}" for k, v in sorted(counts.items())),
                  file=sys.stderr, flush=True)

    summary = fuzz(args.seed_dir, args.n, args.seed, args.timeout, keep_dir=args.keep,
                   kinds=kinds, jobs=args.jobs, progress=progress)
    print(json.dumps(summary, indent=2))
    return 1 if any(summary["outcomes"][k] for k in PROBLEMS) else 0
