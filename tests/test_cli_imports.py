"""A command imports only what it uses: `silog query` and every `--help` run in a fresh
interpreter, which then reports the modules they loaded.

The command modules are loaded lazily (silog/cli/commands.py): `silog --help` lists the
commands without importing them, and each command's module is imported when it is looked up.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from silog.annotate.choice import AnnotatorChoice
from silog.cli import main
from silog.cli.commands import COMMANDS
from silog.converters.wod.convert import ConvertOptions, convert_wod
from silog.queries.build import build_index
from tests.cli_helpers import command_paths
from tests.wod_builders import sequence_frames, write_shards

# Top-level packages that none of these commands uses: each costs 0.05-2 s to import, rich
# (their output is plain text) about as much as the rest of a query.
HEAVY = frozenset({"torch", "pyarrow", "matplotlib", "transformers", "numpy", "zenoh", "rich"})
# A help needs no database either.
HEAVY_FOR_HELP = HEAVY | {"duckdb"}

# Runs the command line once per argument list in one interpreter and writes, for each, its
# exit code, what it printed and the top-level packages loaded so far (so the first run that
# loads a package is the one that imported it).
PROBE = """
import contextlib, io, json, sys
from silog.cli import main

loaded = []
for args in json.loads(sys.argv[1]):
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            main(args, prog_name="silog", terminal_width=100)
        code = 0
    except SystemExit as stop:
        code = stop.code or 0
    packages = sorted({m.split(".")[0] for m in sys.modules})
    loaded.append({"args": args, "code": code, "printed": printed.getvalue(), "packages": packages})
with open(sys.argv[2], "w") as out:
    json.dump(loaded, out)
"""


def _probe(runs: list[list[str]], tmp_path: Path) -> list[dict]:
    report = tmp_path / "loaded.json"
    subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(runs), str(report)],
        check=True,
        capture_output=True,
    )
    return json.loads(report.read_text())


def _first_imports(loaded: list[dict], packages: frozenset[str]) -> dict[str, str]:
    """Each of ``packages`` that got loaded -> the first command line that loaded it."""
    first: dict[str, str] = {}
    for run in loaded:
        for package in packages & set(run["packages"]):
            first.setdefault(package, " ".join(run["args"]))
    return first


@pytest.fixture(scope="module")
def index(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("query")
    sequence = "ab" * 16
    labels = root / "labels.jsonl"
    labels.write_text(json.dumps({"frame_name": f"{sequence}-010", "intent": "yielding"}) + "\n")
    convert_wod(
        write_shards(root / "in", sequence_frames(sequence, 30), shards=1),
        ConvertOptions(out_dir=root / "logs", annotator=AnnotatorChoice("import", labels)),
    )
    build_index([root / "logs"], root / "index")
    return root / "index"


def test_query_imports_none_of_the_heavy_packages(index: Path, tmp_path: Path) -> None:
    given = ["--index", str(index)]
    runs = [
        ["query", "intent = 'yielding'", *given],
        ["query", "true", "--count", *given],
        ["query", "true", "--format", "json", "--windows-out", str(tmp_path / "w.jsonl"), *given],
        ["query", "--sql", "SELECT intent, count(*) AS n FROM clips GROUP BY intent", *given],
        ["query", "--preset", "hard_braking", *given],  # nothing matches: exit 1
    ]
    loaded = _probe(runs, tmp_path)
    assert [run["code"] for run in loaded] == [0, 0, 0, 0, 1]
    assert "duckdb" in loaded[0]["packages"]  # the query did run
    assert _first_imports(loaded, HEAVY) == {}


def test_help_of_every_command_imports_none_of_the_heavy_packages(tmp_path: Path) -> None:
    """Each help, run lazily in a fresh interpreter, prints what it prints with every command
    module imported (here, in-process), and loads nothing heavy."""
    runs = [["--help"]] + [[*path, "--help"] for path in command_paths(main)]
    loaded = _probe(runs, tmp_path)
    assert all(run["code"] == 0 for run in loaded), [r["args"] for r in loaded if r["code"]]
    assert _first_imports(loaded, HEAVY_FOR_HELP) == {}
    for run in loaded[1:]:
        eager = CliRunner().invoke(main, run["args"], prog_name="silog", terminal_width=100)
        assert run["printed"] == eager.output, run["args"]


def test_top_level_help_lists_the_commands_without_importing_them() -> None:
    script = (
        "import sys\nfrom silog.cli import main\n"
        "try:\n    main(['--help'], prog_name='silog')\nexcept SystemExit:\n    pass\n"
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('silog.cli.'))),"
        " file=sys.stderr)"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    assert result.stderr.split() == ["silog.cli.commands", "silog.cli.common"]
    listed = " ".join(result.stdout.split("Commands:")[1].split())
    for name, spec in COMMANDS.items():
        assert f"{name} {spec.summary}" in listed


def test_every_registered_command_is_listed_and_every_listed_one_registered() -> None:
    context = click.Context(main)
    for name in COMMANDS:
        command = main.get_command(context, name)
        assert command is not None and command.name == name, name
    # Every command module is imported now: nothing they register is missing from the list.
    assert sorted(main.commands) == sorted(COMMANDS)
