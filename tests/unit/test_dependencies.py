"""The rooms depend on each other one way, top to bottom (DESIGN.md, docs/ARCHITECTURE.md):

    cli -> bench -> harness, study -> replay -> sim -> companion -> models, mavlink_io -> geometry

A room may import only rooms in layers below its own: the monitor (companion/) never imports
the simulator, geometry imports nothing of ours. Every import statement counts, including
the lazy ones inside functions and ``importlib.import_module("...")`` with a literal name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# Bottom to top; rooms in one layer may not import each other either.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("geometry",),
    ("mavlink_io", "models"),
    ("companion",),
    ("sim",),
    ("replay",),
    ("harness", "study"),
    ("bench",),
    ("cli",),
)
LAYER_OF = {room: i for i, rooms in enumerate(LAYERS) for room in rooms}


def _imported_rooms(path: Path) -> set[tuple[str, int]]:
    """(top-level package of ours, line) for every import in ``path``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names = [node.args[0].value]
        for name in names:
            top = name.split(".")[0]
            if top in LAYER_OF:
                found.add((top, node.lineno))
    return found


def _violations(room: str) -> list[str]:
    out = []
    for path in sorted((REPO / room).rglob("*.py")):
        for other, line in sorted(_imported_rooms(path)):
            if other != room and LAYER_OF[other] >= LAYER_OF[room]:
                out.append(f"{path.relative_to(REPO)}:{line} imports {other}")
    return out


def test_every_package_of_ours_has_a_layer():
    """A new top-level room must be placed in LAYERS (and in pyproject's package list)."""
    packages = {p.parent.name for p in REPO.glob("*/__init__.py")}
    assert packages == set(LAYER_OF), (
        f"rooms without a layer: {sorted(packages - set(LAYER_OF))}; "
        f"layers without a room: {sorted(set(LAYER_OF) - packages)}"
    )
    pyproject = (REPO / "pyproject.toml").read_text()
    for room in LAYER_OF:
        assert f'"{room}*"' in pyproject, f"{room} missing from pyproject's package list"


@pytest.mark.parametrize("room", sorted(LAYER_OF))
def test_room_imports_only_rooms_below_it(room):
    assert _violations(room) == []


def test_the_checker_sees_lazy_and_importlib_imports(tmp_path):
    """The rule's own check: an import inside a function and an importlib literal are found."""
    f = tmp_path / "m.py"
    f.write_text(
        "import importlib\n"
        "def f():\n"
        "    from sim.world import TaxiWorld\n"
        "    importlib.import_module('replay.run')\n"
    )
    assert {room for room, _ in _imported_rooms(f)} == {"sim", "replay"}
