"""`silog train`, `silog distill`, `silog plan`: the embedded SI planner on logs."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import click

from silog.cli.common import (
    EXIT_USAGE,
    check_output_dir,
    err,
    fail,
    frames_matching,
    index_option,
    log_paths,
    main,
    progress_bar,
    window_spans,
)
from silog.cli.logs import LogProblems, log_reading_options, read_logs

DEFAULT_CACHE = Path(os.environ.get("SILOG_CACHE", Path.home() / ".cache" / "silog")) / "planner"


def cache_option(command: Any) -> Any:
    return click.option(
        "--cache-dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=DEFAULT_CACHE,
        show_default=True,
        help="Decoded, downscaled camera frames (or $SILOG_CACHE/planner); built once per log.",
    )(command)


def device_option(command: Any) -> Any:
    return click.option("--device", help="torch device (default: cuda when present, else cpu).")(
        command
    )


def load_clip_arrays(
    paths: list[Path],
    cache_dir: Path,
    image_size: tuple[int, int],
    problems: LogProblems | None = None,
    check_crc: bool = True,
) -> Any:
    """The clips of ``paths``; with ``problems``, a log that cannot be read is skipped there
    (exit 3 later, or --strict stops) instead of failing the run."""
    from silog.planner.dataset import DatasetError, load_clips

    with progress_bar() as bar:
        task = bar.add_task("load clips", total=len(paths), rate="")

        def on_progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total, rate=f"{done}/{total} logs")

        try:
            return load_clips(
                paths,
                cache_dir,
                image_size,
                progress=on_progress,
                on_damaged=None if problems is None else problems.skip,
                check_crc=check_crc,
            )
        except DatasetError as exc:
            fail(str(exc))


def select_clips(clips: Any, query: str | None, index_dir: Path, windows: Path | None) -> Any:
    """Restrict ``clips`` to an index query's clips or to a windows file's time ranges."""
    import numpy as np

    from silog.planner.dataset import clips_in_windows

    if query is not None:
        names = frames_matching(query, index_dir)
        chosen = np.array(
            [i for i, n in enumerate(clips.frame_names) if n in names], dtype=np.int64
        )
    elif windows is not None:
        chosen = clips_in_windows(clips, window_spans(windows))
    else:
        return clips
    if len(chosen) == 0:
        fail("the selection matches no clip of these logs", EXIT_USAGE)
    return clips.subset(chosen)


@main.command()
@click.argument("positional", nargs=-1, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--logs",
    "sources",
    multiple=True,
    type=click.Path(exists=True, path_type=Path),
    help="Log files or directories of logs (repeatable; or give them as arguments).",
)
@click.option("--query", help="Train only on the clips matching this index filter expression.")
@index_option("Index for --query")
@click.option(
    "--windows",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Train only on clips inside these windows (silog query --windows-out).",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Checkpoint directory; an unfinished run there is resumed.",
)
@click.option("--preset", default="small", show_default=True, help="tiny | small | medium")
@click.option("--epochs", type=click.IntRange(min=1), help="Default: the preset's.")
@click.option("--batch-size", type=click.IntRange(min=1), help="Windows per step per process.")
@click.option("--window-clips", type=click.IntRange(min=1), help="Clips per streaming window.")
@click.option("--lr", type=click.FloatRange(min=0, min_open=True), help="Peak learning rate.")
@click.option("--vqa-fraction", type=click.FloatRange(0, 1), help="Share of VQA-supervised steps.")
@click.option(
    "--cot-visibility",
    type=click.Choice(["full", "no_intent_span", "no_plan", "none"]),
    help="What the action tokens may read of the chain of thought (default: the preset's, "
    "no_plan: all but the Plan step and the intent span, so the intent embedding is the only "
    "intent channel).",
)
@click.option(
    "--condition-on-rule-labels",
    is_flag=True,
    help="Also condition on intents the rules could not decide (pseudo labels); by default "
    "those clips train the unconditional field only, as the seed does.",
)
@click.option("--seed", type=int, default=0, show_default=True)
@cache_option
@device_option
@click.option("--json", "as_json", is_flag=True, help="Print the training summary as JSON.")
def train(
    positional: tuple[Path, ...],
    sources: tuple[Path, ...],
    query: str | None,
    index_dir: Path,
    windows: Path | None,
    out: Path,
    preset: str,
    epochs: int | None,
    batch_size: int | None,
    window_clips: int | None,
    lr: float | None,
    vqa_fraction: float | None,
    cot_visibility: str | None,
    condition_on_rule_labels: bool,
    seed: int,
    cache_dir: Path,
    device: str | None,
    as_json: bool,
) -> None:
    """Train the SI planner (AR chain of thought + intent-guided flow matching) on logs.

    For data-parallel training run it under torchrun (gloo on CPU, nccl on GPUs), giving the
    logs as arguments: torchrun's own parser claims --logs.

        torchrun --nproc_per_node 2 $(which silog) train LOGS --out DIR
    """
    from dataclasses import replace

    from silog.planner.checkpoint import CheckpointError
    from silog.planner.config import ConfigError, default_device
    from silog.planner.config import preset as lookup_preset
    from silog.planner.train import Distributed
    from silog.planner.train import train as train_planner

    try:
        chosen = lookup_preset(preset)
    except ConfigError as exc:
        fail(str(exc), EXIT_USAGE)
    overrides = {
        "epochs": epochs,
        "batch_size": batch_size,
        "window_clips": window_clips,
        "lr": lr,
        "vqa_fraction": vqa_fraction,
        "seed": seed,
        "condition_on_pseudo_labels": condition_on_rule_labels or None,
    }
    train_config = replace(chosen.train, **{k: v for k, v in overrides.items() if v is not None})
    model_config = (
        chosen.model
        if cot_visibility is None
        else replace(chosen.model, fm_cot_visibility=cot_visibility)
    )
    if query is not None and windows is not None:
        fail("use --query or --windows, not both", EXIT_USAGE)
    ddp = Distributed.from_environment()
    if not positional and not sources:
        fail("give the logs to train on (as arguments or with --logs)", EXIT_USAGE)
    check_output_dir(out)
    clips = load_clip_arrays(log_paths(positional + sources), cache_dir, model_config.image_size)
    clips = select_clips(clips, query, index_dir, windows)
    pseudo = float(clips.pseudo_label.mean()) if len(clips) else 0.0
    if pseudo > 0.5 and not condition_on_rule_labels and ddp.main:
        err.print(
            f"[yellow]warning:[/] {pseudo:.0%} of the clips carry rule pseudo-labels and train "
            "only the unconditional field; annotate with --annotator vlm or import for intent "
            "control, or pass --condition-on-rule-labels",
            highlight=False,
        )
    device = device or default_device()
    if ddp.world > 1 and device == "cuda":
        device = f"cuda:{ddp.rank % max(1, __import__('torch').cuda.device_count())}"

    with progress_bar() as bar:
        task = bar.add_task("train", total=None, rate="")

        scene_weighted = train_config.scene_intent_weight > 0

        def on_step(report: Any) -> None:
            norms = " ".join(f"{k} {v:.2f}" for k, v in report.grad_norms.items())
            bar.update(
                task,
                description=f"epoch {report.epoch}/{train_config.epochs}",
                completed=report.step,
                total=report.steps,
                rate=(
                    f"loss {report.loss:.3f} (ar {report.ar_loss:.3f} fm {report.fm_loss:.3f}"
                    + (f" scene {report.scene_loss:.3f}" if scene_weighted else "")
                    + ") "
                    + (f"|grad| {norms} " if norms else "")
                    + f"{report.mode} {report.clips_per_s:.1f} clips/s"
                ),
            )

        def on_prestage(step: int, steps: int, loss: float, clips_per_s: float) -> None:
            bar.update(
                task,
                description="vision pre-stage",
                completed=step,
                total=steps,
                rate=f"scene {loss:.3f} {clips_per_s:.1f} clips/s",
            )

        def on_epoch(report: Any) -> None:
            val = report.val
            decoded = (
                f"; decoded: intent {val['decoded_intent_accuracy']:.0%}, "
                f"ADE@5s {val['decoded_ade5']:.2f} m"
                if "decoded_ade5" in val
                else ""
            )
            text = (
                f"epoch {report.epoch}: train loss {report.train['loss']:.3f}"
                + (f", val ar {val['ar_loss']:.3f} fm {val['fm_loss']:.3f}{decoded}" if val else "")
                + f", {report.seconds:.0f} s"
            )
            bar.console.print(text, highlight=False)

        try:
            result = train_planner(
                clips,
                out,
                model_config,
                train_config,
                preset=preset,
                device=device,
                on_step=on_step if ddp.main else None,
                on_epoch=on_epoch,
                on_prestage=on_prestage if ddp.main else None,
                ddp=ddp,
            )
        except (CheckpointError, ValueError) as exc:
            fail(str(exc))
    if not ddp.main:
        return
    summary = {
        "checkpoint": str(result.checkpoint),
        "sha256": result.sha256,
        "parameters": result.parameters,
        "train_clips": result.train_clips,
        "val_clips": result.val_clips,
        "resumed_from_epoch": result.resumed_from_epoch,
        "epochs": [vars(e) for e in result.epochs],
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        err.print(
            f"checkpoint {result.checkpoint} ({result.sha256[:12]}), "
            f"{result.parameters / 1e6:.2f} M parameters, {result.train_clips} train / "
            f"{result.val_clips} val clips"
        )


@main.command()
@click.option(
    "--teacher",
    type=click.Path(exists=True, path_type=Path),
    required=True,
    help="A trained checkpoint directory.",
)
@click.option(
    "--logs",
    "sources",
    multiple=True,
    type=click.Path(exists=True, path_type=Path),
    help="Logs to distil on (default: the teacher's own training logs).",
)
@click.option(
    "--held-out",
    "held_out",
    multiple=True,
    type=click.Path(exists=True, path_type=Path),
    help="Logs to compare student and teacher on (default: the teacher's validation logs); "
    "never one the teacher or the student trained on.",
)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--epochs", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--batch-size", type=click.IntRange(min=1), default=16, show_default=True)
@click.option("--lr", type=click.FloatRange(min=0, min_open=True), default=1e-3, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@cache_option
@device_option
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def distill(
    teacher: Path,
    sources: tuple[Path, ...],
    held_out: tuple[Path, ...],
    out: Path,
    epochs: int,
    batch_size: int,
    lr: float,
    seed: int,
    cache_dir: Path,
    device: str | None,
    as_json: bool,
) -> None:
    """Distil the teacher's two-pass CFG into a one-pass intent embedder (all else frozen)."""
    from silog.planner.checkpoint import CheckpointError, load_checkpoint
    from silog.planner.config import default_device
    from silog.planner.distill import DistillConfig
    from silog.planner.distill import distill as run_distill

    device = device or default_device()
    try:
        checkpoint = load_checkpoint(teacher, device)
    except CheckpointError as exc:
        fail(str(exc))
    if checkpoint.distilled:
        fail(f"{teacher}: already a distilled checkpoint; give the CFG teacher")
    if out.resolve() == checkpoint.path.resolve():
        fail("--out must differ from the teacher's directory", EXIT_USAGE)
    check_output_dir(out)
    paths = log_paths(sources) if sources else _training_logs(checkpoint)
    held_out_paths = log_paths(held_out) if held_out else _validation_logs(checkpoint)
    trained_on = {Path(p).resolve() for p in checkpoint.stats.get("train_logs") or []}
    trained_on |= {p.resolve() for p in paths}
    overlap = sorted(str(p) for p in held_out_paths if p.resolve() in trained_on)
    if overlap:
        fail(f"held-out logs the teacher or the student trains on: {', '.join(overlap[:3])}")
    size = checkpoint.model.config.image_size
    clips = load_clip_arrays(paths, cache_dir, size)
    held_out_clips = (
        load_clip_arrays(held_out_paths, cache_dir, size) if held_out_paths else clips.subset([])
    )
    config = DistillConfig(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed)
    with progress_bar() as bar:
        task = bar.add_task("distil", total=None, rate="")

        def on_step(epoch: int, step: int, steps: int, loss: float) -> None:
            bar.update(
                task,
                description=f"epoch {epoch}/{epochs}",
                completed=step,
                total=steps,
                rate=f"velocity MSE {loss:.4f}",
            )

        result = run_distill(
            checkpoint,
            clips,
            held_out_clips,
            out,
            config,
            device=device,
            on_step=on_step,
        )
    summary = {
        "checkpoint": str(result.checkpoint),
        "sha256": result.sha256,
        "teacher_sha256": checkpoint.sha256,
        "trainable_parameters": result.trainable_parameters,
        "initial_loss": result.initial_loss,
        "epochs": [vars(r) for r in result.epochs],
        "student_vs_teacher_m": result.student_vs_teacher_m
        if math.isfinite(result.student_vs_teacher_m)
        else None,
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        final = result.epochs[-1].loss if result.epochs else float("nan")
        gap = result.student_vs_teacher_m
        compared = (
            f"student vs teacher plans {gap:.3f} m apart on held-out clips"
            if math.isfinite(gap)
            else "no held-out logs to compare student and teacher on (the teacher names no "
            "validation logs that exist here; pass --held-out)"
        )
        err.print(
            f"distilled checkpoint {result.checkpoint} ({result.sha256[:12]}): velocity MSE "
            f"{result.initial_loss:.4f} -> {final:.4f}; {compared}"
        )


def open_plan_run(
    checkpoint: Path,
    run_name: str,
    device: str | None,
    config_extra: dict[str, Any],
    **overrides: Any,
) -> tuple[Any, Any, Any, str]:
    """The checkpoint, plan settings and run provenance of a plan run (silog plan and
    replay --plan), validated up front: a bad checkpoint, run name or intent fails here."""
    from silog.logformat.topics import InvalidRunName
    from silog.planner.checkpoint import CheckpointError, load_checkpoint
    from silog.planner.config import default_device, to_json
    from silog.planner.inference import PlanSettings
    from silog.planner.plan_log import PlanLogError, PlanRunInfo

    device = device or default_device()
    try:
        loaded = load_checkpoint(checkpoint, device)
        settings = PlanSettings.from_checkpoint(loaded, **overrides)
        settings.check(loaded)
        info = PlanRunInfo(
            run=run_name,
            checkpoint_hash=loaded.sha256,
            checkpoint_path=str(loaded.path),
            config={
                "model": to_json(loaded.model.config),
                "preset": loaded.preset,
                "denoise_steps": settings.denoise_steps,
                "temperature": settings.temperature,
                "scene_intent_prior": settings.scene_intent_prior,
                **config_extra,
            },
            guidance_scale=settings.guidance_scale,
            distilled=settings.distilled,
            forced_intent=settings.forced_intent,
        )
    except (CheckpointError, InvalidRunName, PlanLogError, ValueError) as exc:
        fail(str(exc), EXIT_USAGE if isinstance(exc, InvalidRunName | PlanLogError) else 1)
    return loaded, settings, info, device


def _validation_logs(checkpoint: Any) -> list[Path]:
    """The teacher's held-out logs that still exist here."""
    return [Path(p) for p in checkpoint.stats.get("val_logs") or [] if Path(p).is_file()]


def _training_logs(checkpoint: Any) -> list[Path]:
    logs = checkpoint.stats.get("train_logs") or []
    paths = [Path(p) for p in logs if Path(p).is_file()]
    if not paths:
        fail("the teacher does not name its training logs here; pass --logs", EXIT_USAGE)
    return paths


def _finite(value: float | None) -> float | None:
    """click's FloatRange lets nan through (every comparison with it is false)."""
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number")
    return value


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--checkpoint", type=click.Path(exists=True, path_type=Path), required=True)
@click.option("--run", "run_name", required=True, help="Run name: channels go to /plan/RUN/...")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the planned logs (same file names; originals untouched).",
)
@click.option("--distilled", is_flag=True, help="Use the distilled one-pass embedder.")
@click.option("--intent", "forced_intent", help="Force this intent for every clip.")
@click.option("--intent-sweep", is_flag=True, help="Also write one trajectory per intent.")
@click.option(
    "--guidance-scale",
    type=click.FloatRange(0, 100),
    callback=lambda _ctx, _param, value: _finite(value),
    help="CFG scale w (default: the checkpoint's).",
)
@click.option(
    "--steps", type=click.IntRange(1, 10_000), help="Euler steps (default: the checkpoint's)."
)
@click.option(
    "--temperature",
    type=click.FloatRange(0, 10),
    callback=lambda _ctx, _param, value: _finite(value),
    help="Scale of the starting noise; 0 plans the most likely trajectory, 1 samples "
    "(default: the checkpoint's).",
)
@click.option(
    "--scene-intent-prior",
    type=click.FloatRange(0, 100),
    callback=lambda _ctx, _param, value: _finite(value),
    help="Weight of the scene-intent head (cameras and past states) in choosing the intent "
    "name; 0: the chain of thought alone (default: the checkpoint's).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed.")
@cache_option
@device_option
@log_reading_options
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def plan(
    logs: tuple[Path, ...],
    checkpoint: Path,
    run_name: str,
    out_dir: Path,
    distilled: bool,
    forced_intent: str | None,
    intent_sweep: bool,
    guidance_scale: float | None,
    steps: int | None,
    temperature: float | None,
    scene_intent_prior: float | None,
    seed: int,
    cache_dir: Path,
    device: str | None,
    strict: bool,
    no_crc_check: bool,
    as_json: bool,
) -> None:
    """Run the planner over each log's clips in order and write new logs with /plan/RUN/*.

    A damaged or unreadable log is skipped with a located line (exit 3; --strict: exit 1 at
    once); a log cut short by a crash is planned up to its cut, with a warning (exit 3)."""
    from silog.log_reader import LogError
    from silog.planner.inference import StreamingPlanner
    from silog.planner.plan_log import PlanLogError, write_plan_log

    loaded, settings, info, device = open_plan_run(
        checkpoint,
        run_name,
        device,
        {"seed": seed, "intent_sweep": intent_sweep},
        guidance_scale=guidance_scale,
        denoise_steps=steps,
        temperature=temperature,
        scene_intent_prior=scene_intent_prior,
        distilled=distilled,
        forced_intent=forced_intent,
        sweep=intent_sweep,
        seed=seed,
    )
    planner = StreamingPlanner(loaded, settings, device)
    problems = LogProblems(strict=strict)
    check_crc = not no_crc_check
    # Summaries first, as every command reads logs: cut-short logs warn, unreadable ones skip.
    paths = list(read_logs(log_paths(logs), problems, check_crc=check_crc))
    out_dir.mkdir(parents=True, exist_ok=True)
    clips = load_clip_arrays(
        paths, cache_dir, loaded.model.config.image_size, problems, check_crc=check_crc
    )
    results = []
    with progress_bar() as bar:
        task = bar.add_task("plan clips", total=len(clips), rate="")
        for log_index, path in enumerate(clips.log_paths):

            def planned(index: int = log_index) -> Any:
                for clip_plan in planner.plan_log(clips, index):
                    bar.update(
                        task,
                        advance=1,
                        rate=(
                            f"{clip_plan.intent_name} cot {clip_plan.cot_latency_ms:.0f} ms "
                            f"action {clip_plan.action_latency_ms:.1f} ms"
                        ),
                    )
                    yield clip_plan

            try:
                results.append(
                    write_plan_log(path, out_dir / path.name, planned(), info, check_crc=check_crc)
                )
            except LogError as exc:  # damage outside the clip channels: nothing written for it
                problems.skip(str(exc))
            except PlanLogError as exc:
                fail(str(exc))
    if not results:  # every log damaged past its clips: nothing planned is a failure
        fail(f"no log planned among {', '.join(map(str, paths))}")
    summary = {
        "run": run_name,
        "checkpoint_sha256": loaded.sha256,
        "logs": [str(r.target) for r in results],
        "clips": sum(r.plans_written for r in results),
        "parse_failure_rate": planner.parse_stats.rate,
        "distilled": distilled,
        "guidance_scale": settings.guidance_scale,
        **problems.to_json(),
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        err.print(
            f"{summary['clips']} clips planned into {out_dir} as run {run_name!r}; "
            f"intent parse failures {planner.parse_stats.failures}/{planner.parse_stats.total}"
        )
    problems.exit()
