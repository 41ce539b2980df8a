"""The package's import floors, read from the source (no module is imported).

Every part of silog stands on a floor and imports only from floors below it or from itself.
The log format (``silog.logformat``) is the ground floor; dataset adapters never import each
other (they all stand on the adapter interface, ``silog.converters.interface``, one floor
down), and the WOD adapter is imported only by the command line and by the generator of
synthetic WOD-E2E shards (which writes that adapter's format).
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Folder at the top of the repository -> the package it installs as (see setup.py).
FOLDERS = {
    "silog": "silog",
    "planner": "silog.planner",
    "converters": "silog.converters",
    "queries": "silog.queries",
}
# Lowest first. A part is a top-level module or subpackage of silog, or one dataset adapter.
FLOORS: tuple[frozenset[str], ...] = tuple(
    frozenset(floor)
    for floor in (
        {"silog", "silog.logformat"},
        {"silog.schema_decoder", "silog.output_lock", "silog.orphans", "silog.windows"},
        {"silog.logs"},
        {"silog.log_reader"},
        {"silog.recover", "silog.info", "silog.window_cuts"},
        {"silog.annotate", "silog.replay"},
        {"silog.queries"},
        {"silog.eval"},
        {"silog.converters.interface"},
        {"silog.converters"},
        {"silog.planner", "silog.synth"},
        {"silog.cli"},
        {"silog.__main__"},
    )
)
ADAPTERS = "silog.converters."
INTERFACE = "silog.converters.interface"  # what every adapter implements, no adapter itself
# Who may import an adapter that is not their own: the command line any of them, and the
# synthetic data generator the WOD adapter (it writes WOD-E2E shards).
ADAPTER_CLIENTS = {"silog.converters.wod": {"silog.cli", "silog.synth"}}
ANY_ADAPTER_CLIENTS = {"silog.cli"}
LEGACY_TOP_LEVEL = {"planner", "converters", "queries"}


def _modules() -> Iterator[tuple[str, Path]]:
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            name = ".".join((package, *parts)).removesuffix(".__init__")
            yield name, path


def _imports(module: str, path: Path) -> Iterator[tuple[int, str]]:
    """Absolute names a file imports (``from silog import x`` yields ``silog.x``)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            yield node.lineno, base
            for alias in node.names:
                yield node.lineno, f"{base}.{alias.name}"


def part_of(module: str) -> str:
    parts = module.split(".")
    if module.startswith(ADAPTERS):
        return ".".join(parts[:3])
    return ".".join(parts[:2])


def is_adapter(part: str) -> bool:
    return part.startswith(ADAPTERS) and part != INTERFACE


def floor_of(part: str) -> int | None:
    if is_adapter(part):  # every adapter, a new one too, on the converters' floor
        part = "silog.converters"
    for level, floor in enumerate(FLOORS):
        if part in floor:
            return level
    return None


def _is_module(name: str) -> bool:
    """Whether ``silog.x.y`` names a module or package (not a name imported from one)."""
    for folder, package in FOLDERS.items():
        if name == package or name.startswith(package + "."):
            rest = name.removeprefix(package).lstrip(".").split(".") if name != package else []
            path = ROOT / folder / Path(*rest) if rest else ROOT / folder
            if path.with_suffix(".py").is_file() or (path / "__init__.py").is_file():
                return True
    return False


def violations(modules: Iterable[tuple[str, Path]] | None = None) -> list[str]:
    found: dict[str, str] = {}  # one per import statement
    for module, path in _modules() if modules is None else modules:
        here = part_of(module)
        here_floor = floor_of(here)
        shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        if here_floor is None:
            found[str(shown)] = f"{shown}: {here} stands on no floor (add it to FLOORS)"
            continue
        for line, name in _imports(module, path):
            where = f"{shown}:{line}"
            if where in found:
                continue
            if name.split(".")[0] in LEGACY_TOP_LEVEL:
                found[where] = f"{where}: imports {name}; it installs as silog.{name}"
                continue
            if not name.startswith("silog.") or not _is_module(name):
                continue
            there = part_of(name)
            if there in (here, "silog"):
                continue
            there_floor = floor_of(there)
            clients = ANY_ADAPTER_CLIENTS | ADAPTER_CLIENTS.get(there, set())
            if is_adapter(there) and here not in clients:
                found[where] = f"{where}: {here} imports the adapter {name}"
            elif there_floor is None or there_floor > here_floor:
                found[where] = f"{where}: {here} imports {name} from a floor above it"
            elif there_floor == here_floor:
                found[where] = f"{where}: {here} imports {name} sideways"
    return list(found.values())


def test_no_upward_sideways_or_cross_adapter_imports() -> None:
    assert violations() == []


def test_the_log_format_imports_nothing_of_silog() -> None:
    for module, path in _modules():
        if part_of(module) != "silog.logformat":
            continue
        for line, name in _imports(module, path):
            allowed = name in ("silog", "silog.__version__") or name.startswith("silog.logformat")
            assert allowed or not name.startswith("silog"), f"{path}:{line}: {name}"


@pytest.mark.parametrize(
    ("source", "module", "expected"),
    [
        ("from silog.converters.wod.frame import WodFrame\n", "silog.annotate.x", "adapter"),
        ("from silog.converters.wod import frame\n", "silog.converters.rosbag.x", "adapter"),
        ("from silog.planner.model import SIPlanner\n", "silog.logformat.x", "above"),
        ("from silog.eval import report\n", "silog.annotate.x", "above"),
        ("from silog.replay import player\n", "silog.annotate.x", "sideways"),
        ("from planner.model import SIPlanner\n", "silog.cli.x", "installs as"),
        ("from silog.converters.wod import frame\n", "silog.converters.nuscenes.x", "adapter"),
        ("import silog.cli\n", "silog.converters.nuscenes.x", "above"),
        ("import numpy\n", "silog.newpart.x", "no floor"),
        ("from silog.converters.wod import frame\n", "silog.converters.interface", "adapter"),
        ("from silog.converters import interface\n", "silog.annotate.x", "above"),
    ],
)
def test_the_walk_catches(tmp_path: Path, source: str, module: str, expected: str) -> None:
    path = tmp_path / "x.py"
    path.write_text(source)
    found = violations([(module, path)])
    assert len(found) == 1 and expected in found[0], found


def test_a_new_adapter_may_stand_on_the_interface(tmp_path: Path) -> None:
    path = tmp_path / "x.py"
    path.write_text(
        "from silog.converters.interface import Frame, write_sequence\n"
        "from silog.logformat.frames import frame_name\n"
    )
    assert violations([("silog.converters.nuscenes.x", path)]) == []
