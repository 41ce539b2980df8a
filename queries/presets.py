"""Saved long-tail queries: ``queries/<name>.sql``, a ``--`` description line then a filter
expression over the ``clips`` table."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    expression: str


def load_presets() -> dict[str, Preset]:
    presets = {}
    for entry in sorted(resources.files("silog.queries").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".sql"):
            lines = entry.read_text().splitlines()
            description = " ".join(
                line.removeprefix("--").strip() for line in lines if line.startswith("--")
            )
            expression = "\n".join(line for line in lines if not line.startswith("--")).strip()
            name = entry.name.removesuffix(".sql")
            presets[name] = Preset(name, description, expression)
    return presets
