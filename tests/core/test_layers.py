"""The layers' import direction: operators -> smd_handcap -> solver. The core and the solver
never import the Blender side or bpy (the core's one lazy bridge, bpy_bridge.py, aside), and
the solver knows nothing of the hand."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BLENDER = {"bpy", "mathutils", "bmesh", "addon_utils", "bl_ext", "bl_math"}


def imported(path: Path, root: Path = ROOT) -> set[str]:
    """Top-level names a module imports, relative imports resolved against the repository
    root (`from ..operators import x` in smd_handcap/io/take.py -> 'operators')."""
    parts = path.relative_to(root).with_suffix("").parts
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                names.add(node.module.split(".")[0])
                continue
            base = list(parts[:-1])[:len(parts) - node.level]      # the package it is relative to
            target = base + (node.module.split(".") if node.module else [])
            if target:
                names.add(target[0])
            else:                               # `from .. import solver` at the top: the names
                names.update(a.name for a in node.names)
    return names


def modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", modules("smd_handcap"), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_core_imports_neither_blender_nor_the_operators(path):
    names = imported(path)
    assert "operators" not in names
    if path.name != "bpy_bridge.py":
        assert not names & BLENDER, sorted(names & BLENDER)


@pytest.mark.parametrize("path", modules("solver"), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_solver_imports_nothing_of_the_hand(path):
    names = imported(path)
    assert not names & ({"smd_handcap", "operators"} | BLENDER)


def test_the_check_sees_a_relative_import_of_the_operators(tmp_path):
    """The resolver itself: a core module importing `..operators` is caught."""
    core = tmp_path / "smd_handcap" / "io" / "probe.py"
    core.parent.mkdir(parents=True)
    core.write_text("from ...operators import bake\nfrom .. import model\nimport bpy\n")
    assert imported(core, tmp_path) == {"operators", "smd_handcap", "bpy"}


def test_the_public_api_names_resolve_to_their_modules():
    import importlib

    import smd_handcap
    for name in smd_handcap.__all__:
        module = importlib.import_module(f"smd_handcap.{smd_handcap._PUBLIC[name]}")
        assert getattr(smd_handcap, name) is getattr(module, name), name
    with pytest.raises(AttributeError):
        smd_handcap.no_such_name
