"""``silog index build``: Parquet fragments per log, and the DuckDB database queries run on.

Layout of an index directory::

    manifest.json            log path -> size, mtime, content hash, fragment key
    clips/<key>.parquet      one fragment per log and table (any Parquet reader can use them)
    logs/<key>.parquet
    predictions/             empty until evaluation writes fragments
    index.duckdb             the fragments materialised as tables, rebuilt by every build

Incremental: a log whose size and modification time match the manifest is not read again
(unless its fragments predate a column this version adds, or no longer hash as they did when
written: a damaged or replaced fragment is rebuilt from its log, never passed on; fragments no
build wrote are removed, damaged prediction fragments moved aside); logs that are gone from the
sources are dropped with their fragments. Every file is written under a temporary name and
renamed, so a killed build leaves the previous index usable.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

from silog.log_reader import LogError, read_summary
from silog.logformat.topics import validate_run_name
from silog.queries.database import DATABASE, sql_string
from silog.queries.extract import extract_log, log_key
from silog.queries.tables import TABLES

MANIFEST = "manifest.json"


@dataclass
class BuildReport:
    logs: int = 0
    indexed: int = 0  # read this time (new or changed)
    unchanged: int = 0
    removed: int = 0
    clips: int = 0
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # logs cut short, indexed up to the cut
    # Fragments found damaged or not written by a build: rebuilt from their log, or removed.
    repaired: list[str] = field(default_factory=list)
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
    *,
    check_crc: bool = True,
    strict: bool = False,
) -> BuildReport:
    """Bring ``index_dir`` up to date with the logs under ``sources``.

    ``on_log(path, read)`` is called per log (``read`` False when it was unchanged). A log that
    cannot be read is reported in ``errors`` and left out; the build goes on. A log cut short
    is indexed up to its cut and named in ``warnings``. With ``strict`` the first of either
    raises LogError, before anything is written.
    """
    import time

    started = time.monotonic()
    logs = find_logs(sources)
    if strict:
        for path in logs:
            summary = read_summary(path, check_crc=check_crc)
            if summary.warning is not None:
                raise LogError(f"{summary.warning} (--strict)")
    index_dir.mkdir(parents=True, exist_ok=True)
    for table in TABLES:
        (index_dir / table).mkdir(exist_ok=True)
    manifest = _read_manifest(index_dir)
    report = BuildReport(logs=len(logs))
    current: dict[str, dict[str, object]] = {}
    changed: set[str] = set()
    removed: set[str] = set()
    for path in logs:
        stat = path.stat()
        entry = manifest.get(str(path))
        key = log_key(path)
        if (
            entry is not None
            and entry.get("size") == stat.st_size
            and entry.get("mtime_ns") == stat.st_mtime_ns
            and _fragments_current(index_dir, key, entry, report.repaired)
        ):
            current[str(path)] = entry
            report.unchanged += 1
            if on_log:
                on_log(path, False)
            continue
        try:
            summary = read_summary(path, check_crc=check_crc)
            clips, log_row = extract_log(path, summary, check_crc=check_crc)
            if summary.warning is not None:
                report.warnings.append(summary.warning)
        except (LogError, OSError, ValueError) as exc:
            if strict:
                raise LogError(str(exc)) from None
            report.errors.append(str(exc))
            _remove_fragments(index_dir, key)
            removed.add(key)
            if on_log:
                on_log(path, True)
            continue
        hashes = {
            "clips": _write_parquet(clips, index_dir / "clips" / f"{key}.parquet"),
            "logs": _write_parquet(log_row, index_dir / "logs" / f"{key}.parquet"),
        }
        current[str(path)] = {
            "size": stat.st_size,
            "mtime_ns": stat.st_mtime_ns,
            "key": key,
            "fragment_sha256": hashes,
            "content_hash": log_row.column("content_hash")[0].as_py(),
        }
        report.indexed += 1
        changed.add(key)
        if on_log:
            on_log(path, True)
    for gone, entry in manifest.items():
        if gone not in current:
            _remove_fragments(index_dir, str(entry.get("key", "")))
            removed.add(str(entry.get("key", "")))
            report.removed += 1
    for stray in _remove_strays(index_dir, {str(e.get("key", "")) for e in current.values()}):
        report.repaired.append(f"{stray}: not written by an index build; removed")
        removed.add(stray.stem)
    for damaged in _readable_predictions(index_dir)[1]:
        report.errors.append(
            f"{damaged}: not a readable Parquet file; moved aside as .{damaged.name}.damaged "
            "(rerun silog eval --index for that run)"
        )
    _write_manifest(index_dir, current)
    # A first build, or one after the manifest was lost, starts the database afresh.
    report.clips = (
        build_database(index_dir, changed, removed) if manifest else build_database(index_dir)
    )
    report.seconds = time.monotonic() - started
    return report


def build_database(
    index_dir: Path, changed: set[str] | None = None, removed: set[str] | None = None
) -> int:
    """Bring ``index.duckdb`` up to date with the fragments (atomically); returns the clip count.

    With ``changed``/``removed`` fragment keys and a database of the current schema, only those
    logs' rows are replaced (in a copy that then takes the database's place); otherwise the
    database is rebuilt from every fragment.
    """
    target = index_dir / DATABASE
    if changed is not None and not changed and not removed and target.exists():
        with duckdb.connect(str(target), read_only=True) as con:
            if _has_current_schema(con):
                row = con.execute("SELECT count(*) FROM clips").fetchone()
                return int(row[0]) if row else 0
    tmp = index_dir / f".{DATABASE}.partial"
    tmp.unlink(missing_ok=True)
    incremental = changed is not None and target.exists()
    if incremental:
        shutil.copyfile(target, tmp)
    con = duckdb.connect(str(tmp))
    try:
        if incremental and not _has_current_schema(con):
            con.close()
            tmp.unlink()
            con = duckdb.connect(str(tmp))
            incremental = False
        for table, schema in TABLES.items():
            if incremental and table != "predictions":
                keys = sorted((changed or set()) | (removed or set()))
                if keys:
                    con.execute(f"DELETE FROM {table} WHERE log_key IN ?", [keys])
                fragments = [index_dir / table / f"{k}.parquet" for k in sorted(changed or ())]
                fragments = [f for f in fragments if f.exists()]
                if fragments:
                    con.execute(
                        f"INSERT INTO {table} BY NAME SELECT * FROM {_parquet_scan(fragments)}"
                    )
                continue
            if table == "predictions":
                _load_predictions(con, index_dir)
                continue
            fragments = sorted((index_dir / table).glob("*.parquet"))
            if fragments:
                con.execute(f"CREATE TABLE {table} AS SELECT * FROM {_parquet_scan(fragments)}")
            else:
                empty = schema.empty_table()  # noqa: F841 - read by DuckDB's replacement scan
                con.execute(f"CREATE TABLE {table} AS SELECT * FROM empty")
        clips = con.execute("SELECT count(*) FROM clips").fetchone()
        con.execute("CHECKPOINT")
    finally:
        con.close()
    os.replace(tmp, target)
    return int(clips[0]) if clips else 0


def _load_predictions(con: duckdb.DuckDBPyConnection, index_dir: Path) -> None:
    """Predictions are one fragment per run (``silog eval --index``), small, reloaded whole."""
    con.execute("DROP TABLE IF EXISTS predictions")
    fragments = _readable_predictions(index_dir)[0]
    if fragments:
        con.execute(f"CREATE TABLE predictions AS SELECT * FROM {_parquet_scan(fragments)}")
    else:
        empty = TABLES["predictions"].empty_table()  # noqa: F841 - read by DuckDB's scan
        con.execute("CREATE TABLE predictions AS SELECT * FROM empty")


def store_predictions(index_dir: Path, run: str, table: object) -> int:
    """Replace run ``run``'s predictions fragment and reload the database's predictions
    (atomically: a copy of the database takes its place); returns the run's row count."""
    validate_run_name(run)  # it names the fragment: no path separators
    target = index_dir / DATABASE
    if not target.is_file():
        raise FileNotFoundError(f"no index at {index_dir}; run `silog index build` first")
    (index_dir / "predictions").mkdir(exist_ok=True)
    _write_parquet(table, index_dir / "predictions" / f"run-{run}.parquet")
    tmp = index_dir / f".{DATABASE}.partial"
    shutil.copyfile(target, tmp)
    with duckdb.connect(str(tmp)) as con:
        _load_predictions(con, index_dir)
        row = con.execute("SELECT count(*) FROM predictions WHERE run = ?", [run]).fetchone()
        con.execute("CHECKPOINT")
    os.replace(tmp, target)
    return int(row[0]) if row else 0


def _fragments_current(
    index_dir: Path, key: str, entry: dict[str, object], repaired: list[str]
) -> bool:
    """Whether a log's clips and logs fragments exist with this version's columns and the
    content they were written with: a fragment written before a column was added, or since
    damaged or replaced (its hash differs from the manifest's), is rebuilt from its log."""
    hashes = entry.get("fragment_sha256")
    if not isinstance(hashes, dict):
        return False  # written before fragments were hashed: rebuilt once
    for table in ("clips", "logs"):
        path = index_dir / table / f"{key}.parquet"
        try:
            if _file_sha256(path) != hashes.get(table):
                repaired.append(f"{path}: damaged or replaced; rebuilt from its log")
                return False
            if pq.read_schema(path).names != TABLES[table].names:
                return False
        except (OSError, pa.ArrowInvalid):
            return False
    return True


def _remove_strays(index_dir: Path, keys: set[str]) -> list[Path]:
    """Fragments in clips/ and logs/ that no indexed log wrote (copied in, or left by a tool):
    the database is built from these folders, and other engines read them, so they go."""
    strays = []
    for table in ("clips", "logs"):
        for path in sorted((index_dir / table).glob("*.parquet")):
            if path.stem not in keys:
                path.unlink(missing_ok=True)
                strays.append(path)
    return strays


def _readable_predictions(index_dir: Path) -> tuple[list[Path], list[Path]]:
    """Prediction fragments that read as Parquet, and those that do not: a damaged one is moved
    aside (``.NAME.damaged``) so that neither the database nor another engine reads it."""
    good, damaged = [], []
    for path in sorted((index_dir / "predictions").glob("*.parquet")):
        try:
            pq.read_table(path)
            good.append(path)
        except (OSError, pa.ArrowException):
            path.replace(path.with_name(f".{path.name}.damaged"))
            damaged.append(path)
    return good, damaged


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _parquet_scan(fragments: list[Path]) -> str:
    files = ", ".join(f"'{sql_string(p)}'" for p in fragments)
    return f"read_parquet([{files}], union_by_name = true)"


def _has_current_schema(con: duckdb.DuckDBPyConnection) -> bool:
    for table, schema in TABLES.items():
        rows = con.execute(
            "SELECT column_name FROM information_schema.columns WHERE table_name = ? "
            "ORDER BY ordinal_position",
            [table],
        ).fetchall()
        if [r[0] for r in rows] != schema.names:
            return False
    return True


def _write_parquet(table: object, path: Path) -> str:
    """Write atomically; returns the file's SHA-256 for the manifest."""
    tmp = path.with_name(f".{path.name}.partial")
    pq.write_table(table, tmp, compression="zstd")
    digest = _file_sha256(tmp)
    os.replace(tmp, path)
    return digest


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
