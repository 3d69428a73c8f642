"""The layer order and the file-size limit of the issue, read from the source with ``ast``.

Layers, bottom to top: ``mavlink_dialect`` < ``airframe`` < ``autopilot`` < ``sitl`` < ``gcs``.
A module may import its own layer or a lower one, never a higher one; this covers every
import statement wherever it stands (top level, inside functions, under ``if TYPE_CHECKING:``),
relative imports resolved against the importing module, and ``importlib.import_module`` with
a literal name. The generated bindings cache ``mavlink_dialect/_generated`` is not read.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("mavlink_dialect", "airframe", "autopilot", "sitl", "gcs")
RANK = {name: rank for rank, name in enumerate(LAYERS)}
SKIPPED_DIRS = {"_generated", "__pycache__"}
MAX_LINES = 450


def layer_modules(root: Path) -> Iterator[tuple[str, Path]]:
    """Yield (dotted module name, path) for every module of the layer packages under root."""
    for layer in LAYERS:
        base = root / layer
        if not base.is_dir():
            continue
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(root)
            if SKIPPED_DIRS.intersection(rel.parts):
                continue
            parts = list(rel.with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            yield ".".join(parts), path


def resolve_relative(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of ``from <level dots><target> import ...`` written in module."""
    package = module.split(".") if is_package else module.split(".")[:-1]
    if level - 1 > len(package) - 1:
        raise ValueError(f"relative import beyond the top-level package in {module}")
    base = package[: len(package) - (level - 1)]
    return ".".join([*base, *([target] if target else [])])


def imported_names(tree: ast.AST, module: str, is_package: bool) -> Iterator[tuple[int, str]]:
    """Yield (line, absolute module name) for every import in the tree, wherever it stands."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                name = resolve_relative(module, is_package, node.level, node.module)
            else:
                name = node.module or ""
            if node.module is None or name in RANK:
                # ``from . import x`` / ``from pkg import x``: x may be a submodule.
                for alias in node.names:
                    yield node.lineno, f"{name}.{alias.name}" if name else alias.name
            else:
                yield node.lineno, name
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute | ast.Name)
            and (node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id)
            in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            yield node.lineno, node.args[0].value


def layer_violations(root: Path) -> list[str]:
    """One line per import that runs up the layer order, as ``path:line: module imports x``."""
    found: list[str] = []
    for module, path in layer_modules(root):
        own = RANK[module.split(".")[0]]
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        for line, name in imported_names(tree, module, is_package):
            top = name.split(".")[0]
            if top in RANK and RANK[top] > own:
                rel = path.relative_to(root).as_posix()
                found.append(f"{rel}:{line}: {module} ({LAYERS[own]}) imports {name} ({top})")
    return found


def long_source_files(root: Path, limit: int = MAX_LINES) -> list[str]:
    """Python files outside tests/ (and hidden, build and generated folders) over limit lines."""
    found: list[str] = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        top = rel.parts[0]
        if (
            top in ("tests", "build", "dist")
            or top.endswith(".egg-info")
            or any(part.startswith(".") for part in rel.parts)
            or SKIPPED_DIRS.intersection(rel.parts)
        ):
            continue
        with path.open(encoding="utf-8") as f:
            lines = sum(1 for _ in f)
        if lines > limit:
            found.append(f"{rel.as_posix()}: {lines} lines")
    return found


def test_imports_point_down_the_layers() -> None:
    modules = list(layer_modules(ROOT))
    assert {m.split(".")[0] for m, _ in modules} == set(LAYERS)
    violations = layer_violations(ROOT)
    assert not violations, "imports that run up a layer:\n" + "\n".join(violations)


def test_no_source_file_over_the_line_limit() -> None:
    offenders = long_source_files(ROOT)
    assert not offenders, f"source files over {MAX_LINES} lines:\n" + "\n".join(offenders)


def write_tree(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


CLEAN_TREE = {
    "mavlink_dialect/__init__.py": "from . import links\n",
    "mavlink_dialect/links.py": "import asyncio\n",
    "mavlink_dialect/_generated/x/mod.py": "import gcs.tools\n",  # skipped: the cache
    "airframe/__init__.py": "",
    "airframe/vehicle.py": "from mavlink_dialect.links import x\n",
    "autopilot/__init__.py": "",
    "autopilot/app.py": "from airframe import vehicle\nfrom .law import Gains\n",
    "autopilot/law.py": "import numpy\n",
    "sitl/__init__.py": "",
    "sitl/stack.py": "import autopilot.app\nfrom . import server\n",
    "sitl/sub/mod.py": "from .. import stack\nfrom ..stack import x\nfrom . import y\n",
    "gcs/__init__.py": "",
    "gcs/tools.py": "from sitl.stack import Stack\nimport mavlink_dialect\n",
}


def test_a_clean_tree_passes(tmp_path: Path) -> None:
    write_tree(tmp_path, CLEAN_TREE)
    assert layer_violations(tmp_path) == []


@pytest.mark.parametrize(
    ("rel", "text", "line", "imported"),
    [
        ("autopilot/app.py", "import os\nfrom sitl.vehicle import Vehicle\n", 2, "sitl.vehicle"),
        ("autopilot/app.py", "import gcs.tlog as t\n", 1, "gcs.tlog"),
        ("mavlink_dialect/links.py", "from airframe import mixer\n", 1, "airframe.mixer"),
        ("sitl/fleet.py", "def f():\n    from gcs.stack import Child\n", 2, "gcs.stack"),
        (
            "airframe/vehicle.py",
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import autopilot.law\n",
            3,
            "autopilot.law",
        ),
        ("sitl/sub/mod.py", "from .. import stack\nfrom gcs import fly\n", 2, "gcs.fly"),
        (
            "airframe/x.py",
            "import importlib\nm = importlib.import_module('sitl.cli')\n",
            2,
            "sitl.cli",
        ),
    ],
)
def test_an_upward_import_is_named(
    tmp_path: Path, rel: str, text: str, line: int, imported: str
) -> None:
    write_tree(tmp_path, {**CLEAN_TREE, rel: text})
    violations = layer_violations(tmp_path)
    assert len(violations) == 1, violations
    assert violations[0].startswith(f"{rel}:{line}: ")
    assert f"imports {imported} " in violations[0]


def test_relative_imports_resolve_against_the_module() -> None:
    assert resolve_relative("sitl.server", False, 1, "stack") == "sitl.stack"
    assert resolve_relative("sitl", True, 1, "stack") == "sitl.stack"
    assert resolve_relative("autopilot.services.params", False, 2, "law") == "autopilot.law"
    assert resolve_relative("autopilot.services", True, 2, None) == "autopilot"
    with pytest.raises(ValueError):
        resolve_relative("sitl.server", False, 2, "gcs")


def test_a_long_file_is_named(tmp_path: Path) -> None:
    write_tree(
        tmp_path,
        {
            "gcs/tools.py": "x = 1\n" * (MAX_LINES + 1),
            "gcs/ok.py": "x = 1\n" * MAX_LINES,
            "tests/test_big.py": "x = 1\n" * 1000,
            ".venv/lib/big.py": "x = 1\n" * 1000,
            "mavlink_dialect/_generated/big.py": "x = 1\n" * 1000,
        },
    )
    assert long_source_files(tmp_path) == [f"gcs/tools.py: {MAX_LINES + 1} lines"]
