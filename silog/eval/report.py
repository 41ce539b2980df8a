"""The HTML report of a diff: summary tables in one self-contained ``index.html`` and a
bird's-eye-view PNG per worst clip beside it.

Plots are in the clip's ego frame (base_link) with +x forward pointing up the page and +y
(left) pointing left, so the picture is what the driver sees from above. The directory appears
complete or not at all: everything is written into a temporary sibling, then renamed.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from silog.eval.diff import (
    GROUPINGS,
    METRIC_LABELS,
    METRICS,
    ClipDiff,
    DiffSummary,
    GateCheck,
    PairedClip,
)

IMAGE_SIZE_IN = (6.4, 7.2)
IMAGE_DPI = 100
COLOURS = {"past": "#7f7f7f", "future": "#000000", "a": "#1f77b4", "b": "#d62728"}
RATER_COLOURS = ("#2ca02c", "#9467bd", "#8c564b")


class ReportError(Exception):
    """A report directory that cannot be written."""


@dataclass(frozen=True)
class ReportResult:
    directory: Path
    index: Path
    images: tuple[Path, ...]


def write_report(
    summary: DiffSummary,
    pairs: Sequence[PairedClip],
    out_dir: Path,
    gate: Sequence[GateCheck] = (),
) -> ReportResult:
    """``out_dir/index.html`` and one PNG per worst clip; an existing report there is replaced."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ReportError(f"{out_dir}: exists and is not a directory")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    by_clip = {(str(p.clip.log), p.clip.frame_name): p for p in pairs}
    staging = Path(
        tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=out_dir.parent)
    )
    try:
        names = []
        for rank, diff in enumerate(summary.worst, start=1):
            name = image_name(rank, diff.frame_name)
            pair = by_clip[(diff.log, diff.frame_name)]
            render_clip(pair, diff, staging / name)
            names.append(name)
        (staging / "index.html").write_text(render_html(summary, names, gate), encoding="utf-8")
        _install(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return ReportResult(out_dir, out_dir / "index.html", tuple(out_dir / n for n in names))


def image_name(rank: int, frame_name: str) -> str:
    return f"clip-{rank:03d}-{re.sub(r'[^A-Za-z0-9_-]', '_', frame_name)}.png"


def _install(staging: Path, final: Path) -> None:
    # A non-empty directory cannot be replaced in one rename: move the old one aside first.
    os.chmod(staging, 0o755)  # mkdtemp makes it owner-only; a report is meant to be shared
    if final.exists():
        old = final.with_name(f".{final.name}.{os.getpid()}.old")
        os.replace(final, old)
        os.replace(staging, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, final)


# ---------------------------------------------------------------------------------------------
# Bird's-eye views


def render_clip(pair: PairedClip, diff: ClipDiff, path: Path) -> None:
    """One clip from above: past, logged future, both runs and the rated trajectories."""
    # The object API with an Agg canvas: no pyplot global state, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=IMAGE_SIZE_IN, dpi=IMAGE_DPI)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    clip = pair.clip
    origin = np.zeros((1, 2))

    def draw(points: np.ndarray, **style: object) -> None:
        # Page horizontal is y (left positive, axis inverted below), page vertical is x.
        axes.plot(points[:, 1], points[:, 0], **style)

    for index, (rated, score) in enumerate(
        zip(clip.rated, _scores(clip.rated_scores, len(clip.rated)), strict=True)
    ):
        draw(
            np.concatenate([origin, rated]),
            color=RATER_COLOURS[index % len(RATER_COLOURS)],
            linewidth=5,
            alpha=0.35,
            label=f"rater {index + 1}: score {score:g}",
        )
    draw(clip.past[:, :2], color=COLOURS["past"], marker=".", linewidth=1.5, label="past")
    if clip.future is not None:
        draw(
            np.concatenate([origin, clip.future]),
            color=COLOURS["future"],
            linestyle="--",
            linewidth=1.5,
            zorder=5,  # on top: a run that follows it exactly would hide it
            label="logged future",
        )
    for side, plan, intent in (("a", pair.a, diff.intent_a), ("b", pair.b, diff.intent_b)):
        run = pair.run_a if side == "a" else pair.run_b
        draw(
            np.concatenate([origin, plan.trajectory]),
            color=COLOURS[side],
            marker="o",
            markersize=5 if side == "a" else 3,
            # a drawn wider underneath, so identical plans still show both colours
            linewidth=3.5 if side == "a" else 1.5,
            label=f"{side}: {run} ({intent})",
        )
    axes.plot([0], [0], marker="^", color="black", markersize=9, linestyle="none", label="ego")
    axes.set_aspect("equal", adjustable="datalim")
    axes.invert_xaxis()  # +y is left: larger y further left on the page
    axes.set_xlabel("y (m, left +)")
    axes.set_ylabel("x (m, forward +, up the page)")
    axes.grid(True, linewidth=0.4, alpha=0.5)
    axes.legend(loc="best", fontsize=8)
    axes.set_title(
        f"{diff.frame_name}\nintent a {diff.intent_a} | b {diff.intent_b} | label "
        f"{diff.intent or 'none'}\nmean distance {diff.mean_distance:.2f} m, "
        f"endpoint {diff.endpoint_distance:.2f} m",
        fontsize=9,
    )
    figure.tight_layout()
    figure.savefig(path, format="png")


def _scores(scores: np.ndarray | None, count: int) -> list[float]:
    if scores is None or len(scores) != count:
        return [float("nan")] * count
    return [float(s) for s in scores]


# ---------------------------------------------------------------------------------------------
# HTML

# The report's template, shipped beside this module (package data); autoescaped, so every run
# name, intent and path from the logs reaches the page as text.
_TEMPLATES = jinja2.Environment(
    loader=jinja2.PackageLoader("silog.eval", "templates"),
    autoescape=True,
    trim_blocks=True,
    lstrip_blocks=True,
    keep_trailing_newline=True,
    undefined=jinja2.StrictUndefined,
)
_TEMPLATES.filters["basename"] = lambda path: Path(path).name


def render_html(summary: DiffSummary, images: Sequence[str], gate: Sequence[GateCheck] = ()) -> str:
    groupings = [
        (
            by,
            [(key, g.clips, g.metrics) for key, g in summary.groups[by].items()],
            {key: g.mean_distance for key, g in summary.groups[by].items()},
        )
        for by in GROUPINGS
    ]
    return _TEMPLATES.get_template("report.html").render(
        summary=summary,
        overview=_overview(summary),
        gate=gate,
        metrics=METRICS,
        metric_labels=METRIC_LABELS,
        matrix_rows=list(zip(summary.matrix.intents, summary.matrix.counts, strict=True)),
        groupings=groupings,
        figures=list(zip(summary.worst, images, strict=True)),
    )


def _overview(summary: DiffSummary) -> list[tuple[str, str]]:
    return [
        ("run a", f"{summary.a.run} ({summary.a.checkpoint_hash or 'no checkpoint hash'})"),
        ("run b", f"{summary.b.run} ({summary.b.checkpoint_hash or 'no checkpoint hash'})"),
        ("clips", f"{summary.clips} in {summary.logs} logs"),
        ("mean distance", f"{summary.mean_distance:.4f}"),
        ("mean endpoint distance (5 s)", f"{summary.endpoint_distance:.4f}"),
        ("largest clip distance", f"{summary.max_distance:.4f}"),
        (
            "intent agreement",
            f"{summary.intent_agree}/{summary.clips} ({100 * summary.intent_agreement:.1f} %)",
        ),
    ]
