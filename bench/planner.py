"""Planner benchmark: per-clip latency (CoT decoding, action head), CFG against the distilled
one-pass student side by side in one run, training throughput, and held-out quality.

    .venv/bin/python bench/planner.py                       # build data, train, distil, measure
    .venv/bin/python bench/planner.py --sequences 160 --epochs 12    # the reported run
    .venv/bin/python bench/planner.py --logs DIR --checkpoint CKPT --student CKPT

Without --checkpoint it synthesizes a training split (ground-truth labels imported, so intents
and VQA are the scene script's), trains the small preset and distils it, all cached under
bench_out/planner/. Quality is measured on the held-out validation logs the checkpoint names.
Targets (issue): distilled action head <= 0.6x the CFG teacher's.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from _cache import cached_folder  # noqa: E402

from planner.batching import clip_inputs  # noqa: E402
from planner.checkpoint import Checkpoint, load_checkpoint  # noqa: E402
from planner.config import PRESETS  # noqa: E402
from planner.dataset import ClipArrays, load_clips, sequence_windows  # noqa: E402
from planner.evaluation import evaluate  # noqa: E402
from planner.flow import euler_sample, guided_velocity  # noqa: E402
from planner.inference import clip_noise  # noqa: E402
from planner.memory import MemoryBank  # noqa: E402
from planner.sampling import decode_text, sample_actions  # noqa: E402
from planner.train import StepBuilder, build_model, run_windows, train_tokenizer  # noqa: E402

OUT = ROOT / "bench_out" / "planner"
SILOG = str(Path(sys.executable).with_name("silog"))


def silog(*args: str) -> None:
    subprocess.run([SILOG, *args], check=True, stdout=subprocess.DEVNULL)


def build_logs(folder: Path, sequences: int) -> str:
    silog(
        "synth",
        "wod",
        "--out",
        str(folder / "wod"),
        "--split",
        "training",
        "--sequences",
        str(sequences),
        "--frames",
        "100",
        "--image-size",
        "256x284",
        "--seed",
        "7",
        "--shards",
        "4",
    )
    silog(
        "convert",
        "wod",
        str(folder / "wod"),
        "--out",
        str(folder / "logs"),
        "--workers",
        "2",
        "--annotator",
        "import",
        "--labels",
        str(folder / "wod" / "training_silog_ground_truth.jsonl"),
    )
    return f"{sequences} sequences"


def train_and_distil(folder: Path, logs: Path, epochs: int) -> str:
    silog(
        "train",
        str(logs),
        "--out",
        str(folder / "teacher"),
        "--preset",
        "small",
        "--epochs",
        str(epochs),
        "--cache-dir",
        str(OUT / "cache"),
    )
    silog(
        "distill",
        "--teacher",
        str(folder / "teacher"),
        "--out",
        str(folder / "student"),
        "--cache-dir",
        str(OUT / "cache"),
    )
    return f"small preset, {epochs} epochs"


def median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


@torch.no_grad()
def latency(teacher: Checkpoint, student: Checkpoint, clips: ClipArrays, count: int) -> dict:
    """Per clip: CoT decoding, then the action head three ways from the same prefix and noise."""
    model, tokenizer = teacher.model.eval(), teacher.tokenizer
    student_model = student.model.eval()
    w, steps = teacher.sampling.guidance_scale, teacher.sampling.denoise_steps
    config = model.config
    times: dict[str, list[float]] = {
        "cot": [],
        "cfg_batched": [],
        "cfg_two_passes": [],
        "distilled": [],
    }
    tokens = []
    for index in range(min(count, len(clips))):
        inputs = clip_inputs(
            clips, np.array([index]), tokenizer, config, np.array([config.uncond_index])
        )
        bank = MemoryBank.empty(1, config.bank_capacity, config.d_model, torch.device("cpu"))
        started = time.perf_counter()
        state = model.encode_prefix(inputs, bank)
        decoded = decode_text(model, state, tokenizer)
        times["cot"].append(time.perf_counter() - started)
        tokens.append(len(decoded.ids[0]))
        intent = torch.tensor([0])
        noise = clip_noise(clips.frame_names[index], 0, (1, config.horizon, config.action_dim))

        started = time.perf_counter()
        sample_actions(model, decoded.state, intent, noise, guidance_scale=w, steps=steps)
        times["cfg_batched"].append(time.perf_counter() - started)

        started = time.perf_counter()
        cond_bias = model.intent_bias(intent)
        uncond_bias = model.intent_bias(torch.full_like(intent, config.uncond_index))

        def two_passes(
            x: torch.Tensor, t: torch.Tensor, s=decoded.state, c=cond_bias, u=uncond_bias
        ) -> torch.Tensor:
            cond = model.cached_velocity(s, None, x, t, c)
            return guided_velocity(cond, model.cached_velocity(s, None, x, t, u), w)

        euler_sample(two_passes, noise, steps)
        times["cfg_two_passes"].append(time.perf_counter() - started)

        started = time.perf_counter()
        sample_actions(
            student_model,
            decoded.state,
            intent,
            noise,
            guidance_scale=w,
            steps=steps,
            distilled=True,
        )
        times["distilled"].append(time.perf_counter() - started)
    result = {name: median_ms(values) for name, values in times.items()}
    result["cot_tokens_mean"] = float(np.mean(tokens))
    result["cot_ms_per_token"] = result["cot"] / max(np.mean(tokens), 1)
    result["distilled_over_cfg_batched"] = result["distilled"] / result["cfg_batched"]
    result["distilled_over_cfg_two_passes"] = result["distilled"] / result["cfg_two_passes"]
    return result


def training_throughput(clips: ClipArrays, steps: int) -> dict:
    """Clips per second of full training steps (forward + backward + AdamW) on the small preset."""
    preset = PRESETS["small"]
    tokenizer = train_tokenizer(clips)
    model = build_model(preset.model, tokenizer, clips, 0).train()
    builder = StepBuilder(clips, tokenizer, model.config, preset.train)
    windows = sequence_windows(clips, preset.train.window_clips)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    rng = np.random.default_rng(0)
    durations, done = [], []
    for step in range(steps + 1):
        batch = [windows[int(j)] for j in rng.integers(0, len(windows), preset.train.batch_size)]
        started = time.perf_counter()
        losses = run_windows(
            model, builder, batch, builder.mode(rng), rng, torch.device("cpu"), dropout=True
        )
        loss = losses["ar"] + losses["fm"] + 0.1 * losses["proto"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step:  # the first step pays for allocator warm-up
            durations.append(time.perf_counter() - started)
            done.append(sum(len(w) for w in batch))
    return {
        "clips_per_s": sum(done) / sum(durations),
        "step_s": statistics.median(durations),
        "clips_per_step": float(np.mean(done)),
        "parameters_m": model.parameter_count() / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequences", type=int, default=40)
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--logs", type=Path, help="Use these logs instead of synthesizing.")
    parser.add_argument("--checkpoint", type=Path, help="A trained teacher (skips training).")
    parser.add_argument("--student", type=Path, help="Its distilled student.")
    parser.add_argument("--latency-clips", type=int, default=40)
    parser.add_argument("--train-steps", type=int, default=5)
    parser.add_argument("--json", type=Path, help="Also write every figure to this file.")
    args = parser.parse_args()
    torch.set_num_threads(2)

    if args.checkpoint is None:
        data = cached_folder(
            OUT / f"data-{args.sequences}", lambda f: build_logs(f, args.sequences)
        )
        logs = args.logs or data / "logs"
        runs = cached_folder(
            OUT / f"runs-{args.sequences}-{args.epochs}",
            lambda f: train_and_distil(f, logs, args.epochs),
        )
        teacher_dir, student_dir = runs / "teacher", runs / "student"
    else:
        teacher_dir, student_dir = args.checkpoint, args.student
        if student_dir is None:
            parser.error("--checkpoint needs --student")
    teacher, student = load_checkpoint(teacher_dir), load_checkpoint(student_dir)
    val_logs = [Path(p) for p in teacher.stats.get("val_logs", [])]
    train_logs = [Path(p) for p in teacher.stats.get("train_logs", [])]
    size = teacher.model.config.image_size
    val = load_clips(val_logs, OUT / "cache", size)
    params = teacher.model.parameter_count() / 1e6
    print(
        f"teacher {teacher.path} ({teacher.sha256[:12]}), {params:.2f} M "
        f"parameters; {len(val)} held-out clips from {len(val_logs)} logs",
        flush=True,
    )

    figures: dict = {"latency": latency(teacher, student, val, args.latency_clips)}
    lat = figures["latency"]
    print("\nper-clip latency (median, batch 1, 2 CPU threads)")
    print(
        f"  CoT decoding            {lat['cot']:8.1f} ms  ({lat['cot_tokens_mean']:.0f} tokens, "
        f"{lat['cot_ms_per_token']:.2f} ms/token, KV cache)"
    )
    print(
        f"  action head, CFG batched {lat['cfg_batched']:7.2f} ms  (cond + uncond rows in one pass)"
    )
    print(f"  action head, CFG 2 passes{lat['cfg_two_passes']:7.2f} ms")
    print(f"  action head, distilled   {lat['distilled']:7.2f} ms  (one row)")
    print(
        f"  distilled / CFG batched    {lat['distilled_over_cfg_batched']:.2f}   "
        f"distilled / CFG 2 passes {lat['distilled_over_cfg_two_passes']:.2f}   (target <= 0.6)"
    )

    train_clips = load_clips(train_logs[:20], OUT / "cache", size) if train_logs else val
    figures["training"] = training_throughput(train_clips, args.train_steps)
    tr = figures["training"]
    print(
        f"\ntraining, small preset: {tr['clips_per_s']:.1f} clips/s "
        f"({tr['step_s']:.2f} s per step of {tr['clips_per_step']:.0f} clips, "
        f"{tr['parameters_m']:.2f} M parameters)"
    )

    figures["quality"] = evaluate(teacher, val, student=student, guidance_scales=(1.0, 3.0))
    print_quality(figures["quality"])
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))


def print_quality(q: dict) -> None:
    print(f"\nheld-out quality ({q['clips']} clips, {q['logs']} logs)")
    print(f"  {'':22s} {'ADE@3s':>7s} {'ADE@5s':>7s} {'FDE@3s':>7s} {'FDE@5s':>7s}")
    for name, m in q["displacement"].items():
        print(f"  {name:22s} {m['ade3']:7.2f} {m['ade5']:7.2f} {m['fde3']:7.2f} {m['fde5']:7.2f}")
    intent = q["intent"]
    print(
        f"  decoded-CoT intent accuracy {intent['accuracy']:.1%} on {intent['labelled_clips']} "
        f"labelled clips; parse failures {intent['parse_failure_rate']:.1%}"
    )
    for name, s in q.get("sweep", {}).items():
        if s is None:
            continue
        if name == "labeler_ceiling":
            print(f"  labeler ceiling on ground truth: {s['macro']:.1%} macro")
            continue
        f = s["faithfulness"]
        print(
            f"  sweep {name:16s} faithful {f['macro']:.1%} macro (lon {f['macro_lon']:.1%}, "
            f"lat {f['macro_lat']:.1%}); MPED@5s {s['mped5_m']:.2f} m, "
            f"{s['label_classes']:.1f} label classes per scene"
        )
    if "student_vs_teacher" in q:
        g = q["student_vs_teacher"]
        print(
            f"  student vs CFG teacher: {g['mean_waypoint_distance_m']:.3f} m mean waypoint "
            f"distance, {g['endpoint_distance_m']:.3f} m at 5 s"
        )


if __name__ == "__main__":
    main()
