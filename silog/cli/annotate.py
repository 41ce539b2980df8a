"""`silog annotate`: new clip labels for existing logs."""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import click

from silog.cli.common import (
    EXIT_SKIPPED_INPUT,
    annotation_options,
    annotator_choice,
    err,
    fail,
    log_paths,
    main,
    print_label_warnings,
    progress_bar,
)
from silog.cli.logs import LogProblems, log_reading_options, read_logs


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
@log_reading_options
def annotate(
    logs: tuple[Path, ...],
    out_dir: Path,
    annotator: str,
    labels: Path | None,
    as_json: bool,
    strict: bool,
    no_crc_check: bool,
    **vlm: Any,
) -> None:
    """Re-annotate existing logs into new files; every other message is copied bit-exact.

    A damaged log is one located line and gets no output (exit 3; --strict: exit 1 before
    anything is written); a log cut short by a crash gives a complete, indexed log of what
    was recovered, with a warning (exit 3).

    Exit codes: 1 also when no line of --labels names a frame of the logs, 3 when the VLM did
    not answer for some clips and the rules labelled them."""
    from silog.annotate.relabel import relabel_log
    from silog.log_reader import LogError

    choice = annotator_choice(annotator, labels, vlm)
    problems = LogProblems(strict=strict)
    summaries = read_logs(log_paths(logs), problems, check_crc=not no_crc_check)
    paths = list(summaries)
    # As the log records it: a cut or a copy is named otherwise (the name is the fallback).
    sequences = [summaries[path].sequence_id or path.stem for path in paths]
    if choice.name == "import" and not choice.labelled_sequences & set(sequences):
        fail(f"no line of {labels} is for the sequences of these logs; wrong file or split?")
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    frames: dict[str, set[int]] = {}
    with progress_bar() as bar:
        task = bar.add_task("annotate logs", total=len(paths), rate="")
        for path, sequence_id in zip(paths, sequences, strict=True):
            try:
                result = relabel_log(
                    path,
                    out_dir / path.name,
                    choice.for_sequence(sequence_id),
                    summaries[path],
                    check_crc=not no_crc_check,
                )
            except LogError as exc:  # damage inside a chunk: no output for this log
                problems.skip(str(exc))
                bar.update(task, advance=1)
                continue
            except ValueError as exc:
                fail(str(exc))
            results.append(result)
            frames.setdefault(sequence_id, set()).update(result.frames)
            bar.update(task, advance=1, rate=f"{result.clips} clips")
    warnings = choice.unmatched_labels(frames)
    fallbacks = sum(r.fallbacks for r in results)
    summary = {
        "logs": [str(r.target) for r in results],
        "clips": sum(r.clips for r in results),
        "fell_back_to_rules": fallbacks,
        "messages_copied": sum(r.messages_copied for r in results),
        "label_counts": dict(
            sorted(sum((Counter(r.label_counts) for r in results), Counter()).items())
        ),
        "label_warnings": warnings,
        **problems.to_json(),
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        why = {"import": "no label line", "vlm": "the VLM gave no answer"}.get(choice.name)
        fell_back = f" ({fallbacks} labelled by the rules: {why})" if fallbacks else ""
        err.print(
            f"{len(results)} logs relabelled into {out_dir}: {summary['clips']} clips"
            f"{fell_back}, {summary['messages_copied']} messages copied unchanged",
            highlight=False,
        )
        print_label_warnings(warnings)
    if choice.no_line_matched(warnings):
        fail(f"no line of {labels} names a frame of these logs; every clip has the rules label")
    if choice.name == "vlm" and fallbacks:
        sys.exit(EXIT_SKIPPED_INPUT)
    problems.exit()
