"""Running user queries on an index, safely.

User text is SQL, so the connection is what keeps it harmless: the index database is opened
read-only, with external access (files, network, extensions) disabled and the configuration
locked before any user text runs, and only a single SELECT statement is accepted. A filter
cannot read ``/etc/passwd``, ``COPY`` anywhere, ``ATTACH`` a database, or ``INSTALL``/``LOAD``
an extension; each attempt gets a clear error. Nothing about the machine is readable either:
functions and views that report settings, paths, databases or extensions (``duckdb_settings()``
shows the home directory) are refused before the query runs, from its parsed form. Every query
runs under a time limit (``timeout_s``), after which DuckDB is interrupted.
"""

from __future__ import annotations

import json
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import duckdb

from silog.queries.database import DATABASE, sql_string

_SAFE_CONFIG = {
    "enable_external_access": "false",
    "autoinstall_known_extensions": "false",
    "autoload_known_extensions": "false",
    "allow_unsigned_extensions": "false",
    "lock_configuration": "true",
}
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
DEFAULT_TIMEOUT_S = 10.0
# Functions and relations that describe the machine rather than the index: settings (home,
# temp and secret directories), attached databases (their paths), extensions (install paths),
# secrets, the platform. Names are compared lower-cased; the prefixes cover their families.
_HIDDEN_PREFIXES = ("duckdb_", "pragma_", "pg_")
_HIDDEN_NAMES = frozenset(
    {
        "current_setting",
        "getenv",
        "which_secret",
        "glob",
        "current_database",
        "current_catalog",
        "version",
        "sniff_csv",
    }
)
# SHOW/DESCRIBE of these names lists settings or databases instead of a relation.
_HIDDEN_SHOW = frozenset({"__show_tables_expanded", "databases", "all"})
WINDOW_COLUMNS = ("log", "t_start", "t_end")


class QueryError(ValueError):
    """A query that was refused or failed; the message says why."""


class QueryTimeoutError(QueryError):
    """A query that ran past its time limit and was interrupted."""


@dataclass(frozen=True)
class QueryResult:
    columns: list[str]
    rows: list[tuple[Any, ...]]

    def records(self) -> list[dict[str, Any]]:
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]

    def windows(self) -> list[dict[str, Any]]:
        """The clip windows (log, t_start, t_end, ...) of the rows, for export, replay, diff."""
        missing = [c for c in WINDOW_COLUMNS if c not in self.columns]
        if missing:
            raise QueryError(
                f"the result has no {', '.join(missing)} column: select log, t_start and t_end "
                "to get clip windows"
            )
        extra = [
            c for c in ("sequence_id", "clip_index", "frame_name", "intent") if c in self.columns
        ]
        return [{k: r[k] for k in (*WINDOW_COLUMNS, *extra)} for r in self.records()]


class IndexQuery:
    """A read-only, sandboxed connection to an index built by ``silog index build``."""

    def __init__(self, index_dir: Path, *, timeout_s: float | None = DEFAULT_TIMEOUT_S) -> None:
        # One budget for the whole command: a table view runs up to three queries.
        self._deadline = None if timeout_s is None else time.monotonic() + timeout_s
        self._timeout_s = timeout_s
        database = index_dir / DATABASE
        if not database.is_file():
            raise QueryError(
                f"no index at {index_dir} (missing {DATABASE}); run `silog index build` first"
            )
        try:
            self._con = duckdb.connect(str(database), read_only=True, config=_SAFE_CONFIG)
        except duckdb.Error as exc:
            raise QueryError(f"cannot open the index {database}: {exc}") from exc
        self._columns: dict[str, list[str]] = {}

    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> IndexQuery:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def columns(self, table: str = "clips") -> list[str]:
        cached = self._columns.get(table)
        if cached is not None:
            return cached
        # An empty result's description, not information_schema: on a fresh connection that
        # costs ~13 ms, a third of a whole query. ``table`` is one of tables(), never user text.
        quoted = table.replace('"', '""')
        cursor = self._con.execute(f'SELECT * FROM "{quoted}" LIMIT 0')
        self._columns[table] = [d[0] for d in cursor.description or []]
        return self._columns[table]

    def tables(self) -> list[str]:
        return [r[0] for r in self._con.execute("SHOW TABLES").fetchall()]

    def filter(
        self,
        expression: str,
        *,
        order_by: list[str] | None = None,
        limit: int | None = None,
        count: bool = False,
        columns: list[str] | None = None,
        run: str | None = None,
    ) -> QueryResult:
        """Clips matching a SQL boolean expression over the ``clips`` table (``columns``: only
        those, which is much faster than all of them when ``cot_text`` is not needed).

        With ``run``, the expression sees each clip joined with that plan run's evaluation
        (``ade5``, ``rfs``, ``decoded_intent`` ...: the predictions table's columns) and only
        clips the run evaluated match."""
        if not expression.strip():
            raise QueryError("empty filter expression")
        if run is None:
            source, known, what = "", self.columns(), f"filter {expression!r}"
        else:
            source, extra = self._run_clips(run)
            known, what = self.columns() + extra, f"filter {expression!r} on run {run!r}"
        where = f"FROM clips WHERE ({expression})"
        if count:
            return self._run(f"{source}SELECT count(*) AS clips {where}", what=what)
        names = [_quoted(c, known) for c in columns] if columns else ["*"]
        keys = _sort_keys(order_by or ["log", "t_anchor"], known)

        def listing(table: str) -> str:
            return ", ".join(f"{table}{n}" for n in names)

        def ordering(table: str) -> str:
            return ", ".join(f"{table}{name} {direction}" for name, direction in keys)

        if limit is None or source:
            cap = f" LIMIT {int(limit)}" if limit is not None else ""
            sql = f"{source}SELECT {listing('')} {where} ORDER BY {ordering('')}{cap}"
        else:
            # Sort row ids, not whole rows: carrying every column (CoT text included) through
            # the sort of all candidates costs more than fetching the few rows kept. The sort
            # keys ride along in `picked`, so the final order uses those. (A run's joined clips
            # have no row ids; a run holds its evaluated clips only, so it sorts few rows.)
            sort_columns = ", ".join(name for name, _ in keys)
            sql = (
                f"WITH picked AS (SELECT rowid AS picked_row, {sort_columns} {where} "
                f"ORDER BY {ordering('')} LIMIT {int(limit)}) "
                f"SELECT {listing('c.')} FROM picked JOIN clips c ON c.rowid = picked_row "
                f"ORDER BY {ordering('picked.')}"
            )
        return self._run(sql, what=what)

    def runs(self) -> list[str]:
        rows = self._con.execute("SELECT DISTINCT run FROM predictions ORDER BY 1").fetchall()
        return [r[0] for r in rows]

    def _run_clips(self, run: str) -> tuple[str, list[str]]:
        """A ``WITH clips AS (...)`` that stands for the clips joined with ``run``'s evaluation,
        and the prediction columns it adds."""
        runs = self.runs()
        if run not in runs:
            known_runs = ", ".join(runs) or "none (run silog eval --index first)"
            raise QueryError(f"no evaluated run {run!r} in the index; runs: {known_runs}")
        # The predictions table's own columns, less the join keys the clips have already.
        extra = [c for c in self.columns("predictions") if c not in self.columns()]
        # By frame name; where the evaluated log itself is indexed, only its clips: an index
        # over both the source logs and their planned copies holds every frame name twice.
        source = (
            "WITH clips AS (SELECT c.*, "
            + ", ".join(f"p.{c}" for c in extra)
            + " FROM main.clips c JOIN main.predictions p ON p.frame_name = c.frame_name"
            + f" WHERE p.run = '{sql_string(run)}'"
            + " AND (p.log_key = c.log_key"
            + " OR p.log_key NOT IN (SELECT log_key FROM main.clips))) "
        )
        return source, extra

    def select(self, sql: str, *, limit: int | None = None) -> QueryResult:
        """A full SELECT over the documented tables (``clips``, ``logs``, ``predictions``)."""
        if limit is not None:
            sql = f"SELECT * FROM ({sql.strip().rstrip(';')}) LIMIT {int(limit)}"
        return self._run(sql, what="query")

    def _run(self, sql: str, *, what: str) -> QueryResult:
        try:
            statements = self._con.extract_statements(sql)
        except duckdb.Error as exc:
            raise QueryError(self._explain(what, exc)) from None
        if len(statements) != 1:
            raise QueryError(
                f"{what}: exactly one SELECT statement is allowed, got {len(statements)}"
            )
        if statements[0].type != duckdb.StatementType.SELECT:
            raise QueryError(f"{what}: only SELECT is allowed, got {statements[0].type.name}")
        self._refuse_machine_details(sql, what)
        remaining = None if self._deadline is None else self._deadline - time.monotonic()
        if remaining is not None and remaining <= 0:
            raise self._timed_out(what)
        timer = None if remaining is None else threading.Timer(remaining, self._con.interrupt)
        if timer is not None:
            timer.daemon = True
            timer.start()
        try:
            cursor = self._con.execute(sql)
            columns = [d[0] for d in cursor.description or []]
            return QueryResult(columns, cursor.fetchall())
        except duckdb.InterruptException:
            raise self._timed_out(what) from None
        except duckdb.Error as exc:
            raise QueryError(self._explain(what, exc)) from None
        finally:
            if timer is not None:
                timer.cancel()

    def _timed_out(self, what: str) -> QueryTimeoutError:
        return QueryTimeoutError(
            f"{what}: stopped after the time limit of {self._timeout_s:g} s (--timeout S for "
            "more, 0 for none)"
        )

    def _refuse_machine_details(self, sql: str, what: str) -> None:
        """Refuse a query naming any function or relation of the hidden families. The check
        walks DuckDB's own parse tree, so quoting, case or nesting do not hide a call."""
        row = self._con.execute("SELECT json_serialize_sql(?)", [sql]).fetchone()
        tree = json.loads(row[0]) if row else {"error": True}
        if tree.get("error"):
            raise QueryError(
                f"{what}: this form of SELECT cannot be checked by the sandbox "
                f"({tree.get('error_message', 'not serializable')}); write it as a plain SELECT"
            )
        for name in _named_things(tree):
            lowered = name.lower()
            if lowered in _HIDDEN_NAMES or lowered.startswith((*_HIDDEN_PREFIXES, "show ")):
                raise QueryError(
                    f"{what}: {name} is not available: it describes the machine, not the index"
                )

    def _explain(self, what: str, exc: duckdb.Error) -> str:
        message = str(exc).strip()
        tables = ", ".join(f"{t} ({', '.join(self.columns(t))})" for t in self.tables())
        return f"{what} failed: {message}\navailable tables and columns: {tables}"


def _named_things(node: object) -> list[str]:
    """Function names, table names and SHOW targets anywhere in a serialized parse tree
    (iterative: a deeply nested expression must not exhaust the Python stack)."""
    names: list[str] = []
    stack = [node]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            for key in ("function_name", "table_name", "schema_name", "catalog_name"):
                value = item.get(key)
                if isinstance(value, str) and value:
                    names.append(value)
            if item.get("type") == "SHOW_REF":
                target = item.get("table_name")
                if isinstance(target, str) and target.lower() in _HIDDEN_SHOW:
                    names.append("SHOW ALL" if target.startswith("__") else f"SHOW {target}")
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return names


def _quoted(name: str, columns: list[str]) -> str:
    if not _IDENTIFIER.match(name) or name not in columns:
        raise QueryError(f"no column {name!r} in clips ({', '.join(columns)})")
    return f'"{name}"'


def _sort_keys(order_by: list[str], columns: list[str]) -> list[tuple[str, str]]:
    """``["intent", "-speed_start"]`` -> ``[('"intent"', "ASC"), ('"speed_start"', "DESC")]``,
    known columns only."""
    keys = []
    for item in order_by:
        name = item.lstrip("-+")
        if not _IDENTIFIER.match(name) or name not in columns:
            raise QueryError(
                f"cannot order by {item!r}: not a column of clips ({', '.join(columns)})"
            )
        keys.append((f'"{name}"', "DESC" if item.startswith("-") else "ASC"))
    return keys
