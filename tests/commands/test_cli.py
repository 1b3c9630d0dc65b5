"""The command line loads only the command it runs; --help and unknown names see them all."""

import subprocess
import sys

from romo_blender.cli import COMMANDS, main
from romo_blender.constants import REPO_ROOT


def test_a_command_loads_only_its_own_module():
    code = ("import sys; from romo_blender.cli import build_parser; build_parser('inspect'); "
            "print(sorted(m for m in sys.modules if m.startswith('romo_blender.commands.')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['romo_blender.commands.inspect']"


def test_help_and_unknown_commands_list_every_command(capsys):
    for argv in (["--help"], ["nosuch"]):
        try:
            main(argv)
        except SystemExit:
            pass
        text = capsys.readouterr()
        assert all(name in text.out + text.err for name in COMMANDS)


def test_solve_and_process_offer_free_fingers(capsys):
    for command in ("solve", "process"):
        try:
            main([command, "--help"])
        except SystemExit:
            pass
        assert "--no-finger-limits" in capsys.readouterr().out


def test_solve_flags_reach_the_solve_params():
    import argparse
    from romo_blender.solving.params import SolveParams, add_solve_arguments, solve_params_from_args
    p = argparse.ArgumentParser()
    add_solve_arguments(p)
    assert solve_params_from_args(p.parse_args([]), max_fill_gap=7) == SolveParams(max_fill_gap=7)
    got = solve_params_from_args(p.parse_args(["--no-flip-repair", "--finger-hinges", "--no-finger-limits",
                                               "--no-finger-coupling", "--outlier-distance", "0.1"]))
    assert (got.repair_flips, got.finger_hinges, got.finger_limits, got.finger_coupling, got.outlier_distance) == \
        (False, True, False, False, 0.1)
