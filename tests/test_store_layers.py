"""store/ is layered: format imports neither engine nor tools, engine does not import tools, and nothing in
the store imports matplotlib (gtg_data.plots draws the store's figures)."""

from __future__ import annotations

import ast
from pathlib import Path

import gtg_data.store

STORE = Path(gtg_data.store.__file__).parent


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def _layer_imports(layer: str) -> dict[str, set[str]]:
    return {p.name: _imports(p) for p in sorted((STORE / layer).glob("*.py"))}


def test_every_store_module_sits_in_a_layer():
    assert sorted(p.name for p in STORE.glob("*.py")) == ["__init__.py"]
    for layer in ("format", "engine", "tools"):
        assert len(_layer_imports(layer)) > 1, layer


def test_lower_layers_do_not_import_upper_ones():
    for layer, banned in (("format", ("gtg_data.store.engine", "gtg_data.store.tools")),
                          ("engine", ("gtg_data.store.tools",))):
        for name, mods in _layer_imports(layer).items():
            bad = sorted(m for m in mods if m.startswith(banned))
            assert not bad, f"store/{layer}/{name} imports {bad}"


def test_the_store_imports_no_plotting_library():
    for path in STORE.rglob("*.py"):
        assert not {m for m in _imports(path) if m.split(".")[0] == "matplotlib"}, path
