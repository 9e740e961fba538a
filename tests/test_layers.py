"""The package's folders are its layers (docs/architecture.md): every import of a
fabshell module, at module level or inside a function, goes to its own folder
or to a layer below; OpenCascade and build123d are imported only in ``cad/``,
nlopt only in the two optimizer modules that run it."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "fabshell"

# layer of each top-level module or folder: an import may go to a lower layer, or
# stay within its own folder
LAYER = {
    "errors": 0,
    "params": 0,
    "core": 1,
    "shape": 2,
    "elements": 3,
    "optim": 4,
    "cad": 4,
    "search": 5,
    "io": 6,
    "pipeline": 7,
    "fea": 7,
    "api": 8,
    "cli": 9,
    "__main__": 10,
    "bench": 10,
}
# besides: the CLI's `bench` command loads the benchmarks on demand
SIBLINGS_OK = {("errors", "params"), ("params", "errors"), ("cli", "bench")}


def _unit(module: str) -> str:
    """``fabshell.shape.surface`` -> ``shape``; ``fabshell`` -> ``__init__``."""
    parts = module.split(".")
    if len(parts) == 1 or parts[1] not in LAYER:  # the package, or a name of its __init__
        return "__init__"
    return parts[1]


def _imports(path: Path) -> list[tuple[str, int]]:
    """``(absolute module, line)`` of every import in the file."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                if not node.module:  # from . import x: the names are modules or attributes
                    out += [(f"{mod}.{a.name}", node.lineno) for a in node.names]
                    continue
            else:
                mod = node.module or ""
            out.append((mod, node.lineno))
    return out


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_import_goes_down_the_layers_or_stays_in_its_folder():
    wrong = []
    for path in _modules():
        here = _unit("fabshell." + ".".join(path.relative_to(PACKAGE).with_suffix("").parts))
        if here == "__init__":  # the lazy public API names its modules
            continue
        for mod, line in _imports(path):
            if not mod.startswith("fabshell."):
                continue
            there = _unit(mod)
            if there == "__init__" or there == here or (here, there) in SIBLINGS_OK:
                continue
            if LAYER[there] >= LAYER[here]:
                wrong.append(f"{path.relative_to(PACKAGE)}:{line} imports {mod}")
    assert not wrong, "imports against the layers:\n" + "\n".join(wrong)


def test_only_cad_imports_opencascade_and_only_two_optimizer_modules_import_nlopt():
    wrong = []
    for path in _modules():
        rel = path.relative_to(PACKAGE)
        for mod, line in _imports(path):
            top = mod.split(".")[0]
            if top in ("OCP", "build123d") and rel.parts[0] not in ("cad", "bench"):
                wrong.append(f"{rel}:{line} imports {mod}")
            if top == "nlopt" and rel.as_posix() not in (
                "optim/nlopt_phase.py",
                "optim/bearing.py",
                "bench/optimizer.py",
            ):
                wrong.append(f"{rel}:{line} imports {mod}")
    assert not wrong, "\n".join(wrong)


def test_every_folder_is_a_layer():
    # a folder of Python modules is a layer; fabshell/viewer holds the report's
    # JavaScript viewer (package data), no Python
    folders = {
        p.name
        for p in PACKAGE.iterdir()
        if p.is_dir() and p.name != "__pycache__" and any(p.rglob("*.py"))
    }
    assert not list((PACKAGE / "viewer").rglob("*.py"))
    modules = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__"}
    assert folders | modules == set(LAYER), "a module or folder without a layer"
