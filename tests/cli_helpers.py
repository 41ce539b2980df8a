"""Small pieces the CLI tests share: output with rich's wrapping undone."""

from __future__ import annotations


def unwrapped(output: str) -> str:
    """CLI output with rich's line wrapping undone."""
    return " ".join(output.split())
