"""The core's stages import only stages below them, and nothing imports in a circle.

    python -m pytest tests/test_stage_order.py   (or: python tests/test_stage_order.py)

Imports are read with ``ast`` (top-level and inside functions alike), so a lazy import
counts as much as one at the top of a module.
"""

import ast
import os
import sys

CORE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "romo_blender")

# Lowest first: a module may import its own stage and those before it, never one after.
STAGES = ["base", "body", "io", "synth", "tracking", "labelling", "solving", "pipeline",
          "training", "dev", "commands", "cli"]
BASE = {"errors", "blas", "constants", "onnx_sessions", "parallel"}  # romo_blender/*.py below every stage


def stage_of(module: str) -> str:
    """romo_blender.solving.solve -> "solving"; romo_blender.errors -> "base"."""
    parts = module.split(".")[1:]
    if not parts or parts[0] == "__main__":  # the package's entry points (romo_blender.label, -m)
        return "cli"
    return "base" if parts[0] in BASE else parts[0]


def module_name(path: str) -> str:
    rel = os.path.relpath(path, os.path.dirname(CORE))[:-3].split(os.sep)
    return ".".join(rel[:-1] if rel[-1] == "__init__" else rel)


def _is_module(name: str) -> bool:
    """Whether a dotted romo_blender name is a module or package of the core (not a name in one)."""
    path = os.path.join(os.path.dirname(CORE), *name.split("."))
    return os.path.isfile(path + ".py") or os.path.isdir(path)


def imports(path: str):
    """Absolute names of the romo_blender modules (or packages) a file imports."""
    name = module_name(path)
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(open(path).read(), path)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "romo_blender":
                # ``from .. import module`` imports that module, not its package's __init__
                subs = [f"{target}.{a.name}" for a in node.names if _is_module(f"{target}.{a.name}")]
                yield from subs or [target]
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "romo_blender":
                    yield alias.name


def core_files():
    for dirpath, dirs, files in os.walk(CORE):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        yield from (os.path.join(dirpath, f) for f in sorted(files) if f.endswith(".py"))


def graph():
    return {module_name(p): set(imports(p)) for p in core_files()}


def test_stages_import_only_stages_below():
    wrong = []
    for module, targets in graph().items():
        here = stage_of(module)
        assert here in STAGES, f"{module}: stage {here!r} is not in STAGES"
        for target in targets:
            there = stage_of(target)
            if STAGES.index(there) > STAGES.index(here):
                wrong.append(f"{module} ({here}) imports {target} ({there})")
    assert not wrong, "imports up the stage order:\n" + "\n".join(wrong)


def test_no_import_circles():
    g = graph()
    stage_edges = {}
    for module, targets in g.items():
        for target in targets:
            a, b = stage_of(module), stage_of(target)
            if a != b:
                stage_edges.setdefault(a, set()).add(b)
    state = {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(stage_edges.get(node, ())):
            assert state.get(nxt) != "open", "import circle: " + " -> ".join(path + [nxt])
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for stage in sorted(stage_edges):
        if stage not in state:
            visit(stage, [stage])


def test_the_core_never_imports_blender_or_the_blender_layer():
    for path in core_files():
        tree = ast.parse(open(path).read(), path)
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            for n in names:
                top = n.split(".")[0]
                if top in ("bpy", "addon_utils"):
                    assert os.path.basename(path) == "blender_session.py", f"{path} imports {n}"
                assert top not in ("operators", "ui"), f"{path} imports {n}"
                if top == "torch":
                    assert os.sep + "training" + os.sep in path, f"{path} imports torch"


if __name__ == "__main__":
    test_stages_import_only_stages_below()
    test_no_import_circles()
    test_the_core_never_imports_blender_or_the_blender_layer()
    print("stage order ok:", " < ".join(STAGES))
    sys.exit(0)
