"""`silog synth`: synthetic datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from silog.cli.common import (
    EXIT_USAGE,
    err,
    fail,
    main,
    progress_bar,
)

DEFAULT_COUNTERFACTUAL_SHARE = 0.4  # silog.synth.deck's; not imported so that --help stays quick


@main.group()
def synth() -> None:
    """Generate synthetic datasets (no licence or download needed)."""


def _parse_size(_ctx: click.Context, _param: click.Parameter, value: str | None) -> Any:
    if value is None:
        return None
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected WxH, e.g. 972x1079") from None
    return (width, height)


@synth.command("wod")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the shards, side files and ground truth.",
)
@click.option(
    "--split", type=click.Choice(["training", "val", "test"]), default="val", show_default=True
)
@click.option("--sequences", type=click.IntRange(min=1), default=4, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--shards", type=click.IntRange(min=1), default=2, show_default=True)
@click.option(
    "--frames",
    "frames_per_sequence",
    type=click.IntRange(min=1),
    default=None,
    help="Frames per sequence at 10 Hz (default: a short sequence).",
)
@click.option(
    "--image-size",
    callback=_parse_size,
    default=None,
    help="FRONT camera size WxH; 972x1079 is the real size.",
)
@click.option(
    "--sensor-noise",
    type=click.FloatRange(0, 64),
    default=0.0,
    show_default=True,
    help="Camera noise sigma in 8-bit levels; about 12 gives JPEGs as large as real ones.",
)
@click.option(
    "--counterfactual-share",
    type=click.FloatRange(0, 1),
    default=DEFAULT_COUNTERFACTUAL_SHARE,
    show_default=True,
    help="Fraction of the sequences in counterfactual pairs (same past, the cameras decide the "
    "future); 0 for none.",
)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
def synth_wod(
    out_dir: Path,
    split: str,
    sequences: int,
    seed: int,
    shards: int,
    frames_per_sequence: int | None,
    image_size: tuple[int, int] | None,
    sensor_noise: float,
    counterfactual_share: float,
    as_json: bool,
) -> None:
    """Write WOD-E2E shards of procedural driving scenes, in the exact released format."""
    from silog.synth import SynthConfig, generate_wod_split

    overrides: dict[str, Any] = {}
    if frames_per_sequence is not None:
        overrides["frames_per_sequence"] = frames_per_sequence
    if image_size is not None:
        overrides["image_size"] = image_size
    try:
        config = SynthConfig(
            out_dir=out_dir,
            split=split,
            sequences=sequences,
            seed=seed,
            shards=shards,
            sensor_noise=sensor_noise,
            counterfactual_share=counterfactual_share,
            **overrides,
        )
    except ValueError as exc:
        fail(str(exc), EXIT_USAGE)
    with progress_bar() as bar:
        task = bar.add_task("synth frames", total=None, rate="")

        def on_progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            summary = generate_wod_split(config, progress=on_progress)
        except ValueError as exc:
            fail(str(exc), EXIT_USAGE)
    result = {
        "shards": [str(p) for p in summary.shard_paths],
        "ground_truth": str(summary.ground_truth_path),
        "side_files": [str(p) for p in summary.side_files],
        "sequences": len(summary.sequence_ids),
        "frames": summary.frame_count,
        "intent_counts": summary.intent_counts,
        "counterfactual_groups": summary.counterfactual_groups,
    }
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        pairs = summary.counterfactual_groups
        err.print(
            f"wrote {len(summary.shard_paths)} shards, {summary.frame_count} frames of "
            f"{len(summary.sequence_ids)} sequences ({pairs} counterfactual pairs) to {out_dir}"
        )
