"""The DuckDB index over silog logs: build, safe queries, saved long-tail queries."""
