"""``python -m romo_blender COMMAND``: one module per command under ``commands/``.

Each command module has ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
A RomoError is printed as ``error: FILE: reason`` and exits 2; no traceback for
problems the user can fix.
"""

import argparse
import importlib
import sys

from .errors import RomoError

# Order is the order shown in --help.
COMMANDS = ["inspect", "synth", "process", "calibrate", "solve", "eval", "bench", "train", "fuzz"]


def _load(name):
    return importlib.import_module(f".commands.{name}", __package__)


def build_parser(only=None):
    """The command line's parser; ``only``: just that command's (the others' modules, and what
    they import, are then not loaded: a fifth of a second of every run)."""
    parser = argparse.ArgumentParser(prog="python -m romo_blender",
                                     description="RoMo motion-capture labelling and solving.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS if only is None else [only]:
        mod = _load(name)
        p = sub.add_parser(name.replace("_", "-"), help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _command(argv):
    """The command named first in ``argv`` (None: none, an option first, or an unknown name,
    which the full parser reports)."""
    first = argv[0] if argv else None
    return first if first in COMMANDS else None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command(argv)).parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except RomoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
