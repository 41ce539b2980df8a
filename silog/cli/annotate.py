"""`silog annotate`: new clip labels for existing logs."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import click

from silog.cli.common import (
    annotation_options,
    annotator_choice,
    err,
    fail,
    main,
    progress_bar,
)


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the relabelled logs (same file names).",
)
@annotation_options(("rules", "import", "vlm"))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
def annotate(
    logs: tuple[Path, ...],
    out_dir: Path,
    annotator: str,
    labels: Path | None,
    as_json: bool,
    **vlm: Any,
) -> None:
    """Re-annotate existing logs into new files; every other message is copied bit-exact."""
    from converters.wod.frame import split_frame_name
    from silog.annotate.relabel import relabel_log
    from silog.log_reader import LogError

    choice = annotator_choice(annotator, labels, vlm)
    paths = [p for log in logs for p in (sorted(log.glob("*.mcap")) if log.is_dir() else [log])]
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    with progress_bar() as bar:
        task = bar.add_task("annotate logs", total=len(paths), rate="")
        for path in paths:
            try:
                sequence_id = split_frame_name(f"{path.stem}-0")[0]
                result = relabel_log(path, out_dir / path.name, choice.for_sequence(sequence_id))
            except (LogError, ValueError) as exc:
                fail(str(exc))
            results.append(result)
            bar.update(task, advance=1, rate=f"{result.clips} clips")
    summary = {
        "logs": [str(r.target) for r in results],
        "clips": sum(r.clips for r in results),
        "messages_copied": sum(r.messages_copied for r in results),
        "label_counts": dict(
            sorted(sum((Counter(r.label_counts) for r in results), Counter()).items())
        ),
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        err.print(
            f"{len(results)} logs relabelled into {out_dir}: {summary['clips']} clips, "
            f"{summary['messages_copied']} messages copied unchanged"
        )
