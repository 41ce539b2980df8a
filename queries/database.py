"""The index's DuckDB file, shared by its writer (``build``) and its reader (``engine``).

Kept apart from both so that opening an index for a query imports neither the build's Parquet
and log-reading stack nor anything else it does not use.
"""

from __future__ import annotations

from pathlib import Path

DATABASE = "index.duckdb"


def sql_string(text: str | Path) -> str:
    """``text`` for inside a single-quoted SQL literal."""
    return str(text).replace("'", "''")
