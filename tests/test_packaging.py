"""``pip install .`` puts one name in site-packages: ``silog``, with the top-level folders
``planner/``, ``converters/`` and ``queries/`` inside it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# What a checkout holds beside the sources: never part of what is installed.
_NOT_SOURCES = shutil.ignore_patterns(
    ".git",
    ".venv",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    "*.so",
    ".pytest_cache",
    ".ruff_cache",
    "node_modules",
    "bench_out",
    "demo_out",
)


def test_install_adds_only_silog(tmp_path: Path) -> None:
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, ignore=_NOT_SOURCES)
    target = tmp_path / "target"
    target.mkdir()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-index",
            "--no-build-isolation",
            "--target",
            str(target),
            str(source),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    entries = {entry.name for entry in target.iterdir()}
    # pip --target also writes the console script under bin/; nothing else may appear.
    assert entries - {"bin"} == {"silog", "silog-0.1.0.dist-info"}
    if "bin" in entries:
        assert {entry.name for entry in (target / "bin").iterdir()} == {"silog"}
    package = target / "silog"
    assert (package / "planner" / "model.py").is_file()
    assert (package / "converters" / "wod" / "convert.py").is_file()
    assert (package / "converters" / "rosbag" / "import_bag.py").is_file()
    assert sorted(path.name for path in (package / "queries").glob("*.sql"))
    assert sorted(path.name for path in (package / "msg").glob("*.msg"))
    assert (package / "eval" / "templates" / "report.html").is_file()

    # The installed copy imports on its own, its data files included.
    check = (
        "import silog, silog.planner.config, silog.converters.wod.frame, silog.eval.report;"
        "from silog.queries.presets import load_presets;"
        f"assert silog.__file__.startswith({str(package)!r}), silog.__file__;"
        "assert load_presets()"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    subprocess.run([sys.executable, "-c", check], check=True, cwd=tmp_path, env=env, timeout=120)
