"""Fetch the manifest's wheels and build the per-platform extension zips.

    python tools/build_extension.py            # wheels -> validate -> dist/*.zip
    python tools/build_extension.py --validate # manifest check only

Uses Blender's own builder (bl_pkg/cli/blender_ext.py), which ships inside the
PyPI ``bpy`` module, so the zips are exactly what Blender itself would make.
"""

import argparse
import glob
import importlib.util
import os
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def blender_ext_script() -> str:
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.origin:
        sys.exit("error: the bpy module is not installed (pip install bpy==4.2.0)")
    base = os.path.dirname(spec.origin)
    found = glob.glob(os.path.join(base, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        sys.exit(f"error: blender_ext.py not found under {base}")
    return sorted(found)[-1]


def wheel_pip_args(filename: str):
    """pip download arguments that fetch exactly this wheel file."""
    stem = filename[:-4]
    dist, version, py, abi, plat = stem.split("-")[:2] + stem.split("-")[-3:]
    args = ["--only-binary=:all:", "--no-deps", "--python-version", "3.11"]
    if plat == "any":
        args += ["--implementation", "py", "--abi", "none", "--platform", "any"]
    else:
        args += ["--implementation", "cp", "--abi", abi]
        for tag in plat.split("."):
            args += ["--platform", tag]
    return args + [f"{dist}=={version}"]


def fetch_wheels(manifest: dict):
    wheel_dir = os.path.join(ROOT, "wheels")
    os.makedirs(wheel_dir, exist_ok=True)
    for rel in manifest.get("wheels", []):
        target = os.path.normpath(os.path.join(ROOT, rel))
        if os.path.exists(target):
            continue
        print(f"fetching {os.path.basename(target)}")
        cmd = [sys.executable, "-m", "pip", "download", "-q", "-d", wheel_dir]
        subprocess.run(cmd + wheel_pip_args(os.path.basename(target)), check=True)
        if not os.path.exists(target):
            sys.exit(f"error: pip did not produce {os.path.basename(target)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--validate", action="store_true", help="only validate the manifest")
    ap.add_argument("--output-dir", default=os.path.join(ROOT, "dist"))
    args = ap.parse_args(argv)
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as fh:
        manifest = tomllib.load(fh)
    script = blender_ext_script()
    if not args.validate:
        fetch_wheels(manifest)
    subprocess.run([sys.executable, script, "validate", ROOT], check=True)
    if args.validate:
        return 0
    os.makedirs(args.output_dir, exist_ok=True)
    subprocess.run([sys.executable, script, "build", "--source-dir", ROOT,
                    "--output-dir", args.output_dir, "--split-platforms"], check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
