"""Small pieces the CLI tests share: output with rich's wrapping undone, every command."""

from __future__ import annotations

import click


def unwrapped(output: str) -> str:
    """CLI output with rich's line wrapping undone."""
    return " ".join(output.split())


def command_paths(group: click.Group, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command and group under ``group``, as the words that name it (``("export",
    "windows")``). Looks them up as the command line does, so lazily loaded ones count too."""
    context = click.Context(group)
    paths = []
    for name in group.list_commands(context):
        command = group.get_command(context, name)
        if command is None:
            raise LookupError(f"{' '.join((*prefix, name))} is listed but not registered")
        paths.append((*prefix, name))
        if isinstance(command, click.Group):
            paths += command_paths(command, (*prefix, name))
    return paths
