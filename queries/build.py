"""``silog index build``: Parquet fragments per log, and the DuckDB database queries run on.

Layout of an index directory::

    manifest.json            log path -> size, mtime, content hash, fragment key
    clips/<key>.parquet      one fragment per log and table (any Parquet reader can use them)
    logs/<key>.parquet
    predictions/             empty until evaluation writes fragments
    index.duckdb             the fragments materialised as tables, rebuilt by every build

Incremental: a log whose size and modification time match the manifest is not read again;
logs that are gone from the sources are dropped with their fragments. Every file is written
under a temporary name and renamed, so a killed build leaves the previous index usable.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import duckdb
import pyarrow.parquet as pq

from queries.extract import extract_log, log_key
from queries.tables import TABLES
from silog.log_reader import LogError

MANIFEST = "manifest.json"
DATABASE = "index.duckdb"


@dataclass
class BuildReport:
    logs: int = 0
    indexed: int = 0  # read this time (new or changed)
    unchanged: int = 0
    removed: int = 0
    clips: int = 0
    errors: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def to_json(self) -> dict[str, object]:
        return dict(self.__dict__)


def find_logs(sources: Iterable[str | os.PathLike[str]]) -> list[Path]:
    logs: list[Path] = []
    for source in sources:
        path = Path(source)
        if path.is_dir():
            logs.extend(sorted(p for p in path.rglob("*.mcap") if not p.name.startswith(".")))
        elif path.is_file():
            logs.append(path)
        else:
            raise FileNotFoundError(f"no such log or directory: {path}")
    return sorted({p.resolve() for p in logs})


def build_index(
    sources: Iterable[str | os.PathLike[str]],
    index_dir: Path,
    on_log: Callable[[Path, bool], None] | None = None,
) -> BuildReport:
    """Bring ``index_dir`` up to date with the logs under ``sources``.

    ``on_log(path, read)`` is called per log (``read`` False when it was unchanged). A log that
    cannot be read is reported in ``errors`` and left out; the build goes on.
    """
    import time

    started = time.monotonic()
    logs = find_logs(sources)
    index_dir.mkdir(parents=True, exist_ok=True)
    for table in TABLES:
        (index_dir / table).mkdir(exist_ok=True)
    manifest = _read_manifest(index_dir)
    report = BuildReport(logs=len(logs))
    current: dict[str, dict[str, object]] = {}
    for path in logs:
        stat = path.stat()
        entry = manifest.get(str(path))
        key = log_key(path)
        if (
            entry is not None
            and entry.get("size") == stat.st_size
            and entry.get("mtime_ns") == stat.st_mtime_ns
            and all((index_dir / t / f"{key}.parquet").exists() for t in ("clips", "logs"))
        ):
            current[str(path)] = entry
            report.unchanged += 1
            if on_log:
                on_log(path, False)
            continue
        try:
            clips, log_row = extract_log(path)
        except (LogError, OSError, ValueError) as exc:
            report.errors.append(str(exc))
            _remove_fragments(index_dir, key)
            if on_log:
                on_log(path, True)
            continue
        _write_parquet(clips, index_dir / "clips" / f"{key}.parquet")
        _write_parquet(log_row, index_dir / "logs" / f"{key}.parquet")
        current[str(path)] = {
            "size": stat.st_size,
            "mtime_ns": stat.st_mtime_ns,
            "key": key,
            "content_hash": log_row.column("content_hash")[0].as_py(),
        }
        report.indexed += 1
        if on_log:
            on_log(path, True)
    for gone, entry in manifest.items():
        if gone not in current:
            _remove_fragments(index_dir, str(entry.get("key", "")))
            report.removed += 1
    _write_manifest(index_dir, current)
    report.clips = build_database(index_dir)
    report.seconds = time.monotonic() - started
    return report


def build_database(index_dir: Path) -> int:
    """Materialise the fragments into ``index.duckdb`` (atomically); returns the clip count."""
    target = index_dir / DATABASE
    tmp = index_dir / f".{DATABASE}.partial"
    tmp.unlink(missing_ok=True)
    con = duckdb.connect(str(tmp))
    try:
        for table, schema in TABLES.items():
            fragments = sorted((index_dir / table).glob("*.parquet"))
            if fragments:
                files = ", ".join(f"'{_sql_string(p)}'" for p in fragments)
                con.execute(
                    f"CREATE TABLE {table} AS SELECT * FROM read_parquet([{files}], "
                    "union_by_name = true)"
                )
            else:
                empty = schema.empty_table()  # noqa: F841 - read by DuckDB's replacement scan
                con.execute(f"CREATE TABLE {table} AS SELECT * FROM empty")
        clips = con.execute("SELECT count(*) FROM clips").fetchone()
        con.execute("CHECKPOINT")
    finally:
        con.close()
    os.replace(tmp, target)
    return int(clips[0]) if clips else 0


def _sql_string(path: Path) -> str:
    return str(path).replace("'", "''")


def _write_parquet(table: object, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)


def _remove_fragments(index_dir: Path, key: str) -> None:
    if key:
        for table in TABLES:
            (index_dir / table / f"{key}.parquet").unlink(missing_ok=True)


def _read_manifest(index_dir: Path) -> dict[str, dict[str, object]]:
    path = index_dir / MANIFEST
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return {}  # a damaged manifest only costs a full rebuild
    return data.get("logs", {}) if isinstance(data, dict) else {}


def _write_manifest(index_dir: Path, logs: dict[str, dict[str, object]]) -> None:
    path = index_dir / MANIFEST
    tmp = path.with_name(f".{MANIFEST}.partial")
    tmp.write_text(json.dumps({"version": 1, "logs": logs}, indent=1, sort_keys=True))
    os.replace(tmp, path)
