"""Planner benchmark: does the SI planner see? Held-out quality against what a user would run
instead, the images ablated, counterfactual pairs, the distilled student, latency, training.

    .venv/bin/python bench/planner.py --json bench_out/planner.json    # the reported run
    .venv/bin/python bench/planner.py --train-sequences 40 --held-out-sequences 16 --epochs 3
    .venv/bin/python bench/planner.py --logs DIR --held-out DIR --checkpoint CKPT --student CKPT

Without --checkpoint it synthesizes a training split (seed 7) and a held-out validation split
of another seed (8), both with counterfactual groups and ground-truth labels imported, trains
the default preset (timed: train_minutes), distils it, and evaluates on the held-out logs:
the planner, its student, the planner with its images replaced (black frames; another log's
frames), a learned no-camera baseline (ridge + softmax on ego history and route, fitted on the
planner's own training clips), constant velocity and constant turn rate. Everything is cached
under bench_out/planner/. The planner's targets (TARGETS) are printed beside each figure.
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

from silog.planner.batching import clip_inputs  # noqa: E402
from silog.planner.checkpoint import Checkpoint, load_checkpoint  # noqa: E402
from silog.planner.config import PRESETS  # noqa: E402
from silog.planner.dataset import ClipArrays, load_clips, sequence_windows  # noqa: E402
from silog.planner.evaluation import IMAGE_ABLATIONS, evaluate, fit_no_camera  # noqa: E402
from silog.planner.flow import euler_sample, guided_velocity  # noqa: E402
from silog.planner.inference import clip_noise  # noqa: E402
from silog.planner.memory import MemoryBank  # noqa: E402
from silog.planner.sampling import decode_text, sample_actions  # noqa: E402
from silog.planner.train import StepBuilder, build_model, run_windows, train_tokenizer  # noqa: E402

OUT = ROOT / "bench_out" / "planner"
SILOG = str(Path(sys.executable).with_name("silog"))
TRAIN_SEED, HELD_OUT_SEED = 7, 8


def silog(*args: str) -> None:
    subprocess.run([SILOG, *args], check=True, stdout=subprocess.DEVNULL)


def build_split(folder: Path, split: str, sequences: int, seed: int) -> None:
    """A synthetic split with its counterfactual groups, converted with the scene script's
    labels imported (so intents, CoT and VQA are the ground truth)."""
    wod = folder / "wod"
    silog(
        "synth", "wod", "--out", str(wod), "--split", split, "--sequences", str(sequences),
        "--seed", str(seed), "--shards", "4",
    )  # fmt: skip
    silog(
        "convert", "wod", str(wod), "--out", str(folder / "logs"), "--workers", "2",
        "--annotator", "import", "--labels", str(wod / f"{split}_silog_ground_truth.jsonl"),
    )  # fmt: skip


def train_and_distil(
    folder: Path,
    logs: Path,
    held_out: Path,
    preset: str,
    epochs: int | None,
    visibility: str | None,
) -> str:
    extra = [] if epochs is None else ["--epochs", str(epochs)]
    extra += [] if visibility is None else ["--cot-visibility", visibility]
    started = time.perf_counter()
    silog(
        "train", str(logs), "--out", str(folder / "teacher"), "--preset", preset,
        "--cache-dir", str(OUT / "cache"), *extra,
    )  # fmt: skip
    train_s = time.perf_counter() - started
    started = time.perf_counter()
    silog(
        "distill", "--teacher", str(folder / "teacher"), "--out", str(folder / "student"),
        "--held-out", str(held_out), "--cache-dir", str(OUT / "cache"),
    )  # fmt: skip
    distill_s = time.perf_counter() - started
    (folder / "timing.json").write_text(json.dumps({"train_s": train_s, "distill_s": distill_s}))
    return f"{preset} preset, trained in {train_s / 60:.1f} min, distilled in {distill_s:.0f} s"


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


def training_throughput(clips: ClipArrays, steps: int, preset_name: str) -> dict:
    """Clips per second of full training steps (forward + backward + AdamW) of a preset."""
    preset = PRESETS[preset_name]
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
        train = preset.train
        loss = losses["ar"] + train.fm_weight * losses["fm"] + train.proto_weight * losses["proto"]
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


def headline(quality: dict, latency_figures: dict, train_minutes: float | None) -> dict:
    """The figures TARGETS checks, each a float (None where the data has nothing to measure)."""
    displacement, pairs = quality["displacement"], quality["pairs"]
    ablations = quality.get("image_ablations", {})
    ablated = [
        ablations[name]["pairs"]["accuracy"]
        for name in ablations
        if name.startswith("teacher_cfg_images_")
        and ablations[name]["pairs"]["accuracy"] is not None
    ]
    sweep = quality.get("sweep", {})

    def ade5(name: str) -> float | None:
        return displacement[name]["ade5"] if name in displacement else None

    return {
        "intent_accuracy": quality["intent_accuracy"].get("teacher_cfg"),
        "intent_accuracy_no_camera": quality["intent_accuracy"].get("no_camera"),
        "parse_failure_rate": quality["intent"]["parse_failure_rate"],
        "intent_span_constrained_rate": quality["intent"]["constrained_rate"],
        "pair_accuracy": pairs["teacher_cfg"]["accuracy"],
        "pairs": float(pairs["teacher_cfg"]["pairs"]),
        # The better of the two ablations: the pairs must fail under both.
        "pair_accuracy_images_ablated": max(ablated) if ablated else None,
        "pair_accuracy_no_camera": pairs.get("no_camera", {}).get("accuracy"),
        "ade5": ade5("teacher_cfg"),
        "ade5_cv": ade5("constant_velocity"),
        "ade5_ctrv": ade5("constant_turn_rate"),
        "ade5_no_camera": ade5("no_camera"),
        "intent_faithfulness": (sweep.get("teacher_cfg") or {})
        .get("faithfulness", {})
        .get("macro"),
        "labeler_ceiling": (sweep.get("labeler_ceiling") or {}).get("macro"),
        "student_ade5": ade5("student"),
        "student_pair_accuracy": pairs.get("student", {}).get("accuracy"),
        "action_head_ratio_distilled_vs_cfg": latency_figures["distilled_over_cfg_two_passes"],
        "plan_roughness": quality["roughness"]["teacher_cfg"],
        "plan_roughness_logged": quality["roughness"]["logged_future"],
        "train_minutes": train_minutes,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train-sequences", type=int, default=160)
    parser.add_argument("--held-out-sequences", type=int, default=40)
    parser.add_argument("--preset", default="small")
    parser.add_argument("--epochs", type=int, help="Default: the preset's.")
    parser.add_argument("--cot-visibility", help="Default: the preset's (see silog train).")
    parser.add_argument("--logs", type=Path, help="Training logs instead of synthesizing.")
    parser.add_argument("--held-out", type=Path, help="Held-out logs instead of synthesizing.")
    parser.add_argument("--checkpoint", type=Path, help="A trained teacher (skips training).")
    parser.add_argument("--student", type=Path, help="Its distilled student.")
    parser.add_argument("--latency-clips", type=int, default=40)
    parser.add_argument("--train-steps", type=int, default=5)
    parser.add_argument("--json", type=Path, help="Also write every figure to this file.")
    args = parser.parse_args()
    torch.set_num_threads(2)

    train_minutes = None
    if args.checkpoint is None:
        if (args.logs is None) != (args.held_out is None):
            parser.error("give both --logs and --held-out, or neither")
        if args.logs is None:
            train_data = cached_folder(
                OUT / f"train-{args.train_sequences}-seed{TRAIN_SEED}",
                lambda f: build_split(f, "training", args.train_sequences, TRAIN_SEED),
            )
            held_data = cached_folder(
                OUT / f"val-{args.held_out_sequences}-seed{HELD_OUT_SEED}",
                lambda f: build_split(f, "val", args.held_out_sequences, HELD_OUT_SEED),
            )
            logs, held_out = train_data / "logs", held_data / "logs"
        else:
            logs, held_out = args.logs, args.held_out
        tag = f"{args.preset}-{args.epochs or 'default'}-{args.cot_visibility or 'default'}"
        runs = cached_folder(
            OUT / f"runs-{args.train_sequences}-{tag}",
            lambda f: train_and_distil(
                f, logs, held_out, args.preset, args.epochs, args.cot_visibility
            ),
        )
        teacher_dir, student_dir = runs / "teacher", runs / "student"
        train_minutes = json.loads((runs / "timing.json").read_text())["train_s"] / 60
        held_out_logs = sorted(held_out.glob("*.mcap"))
    else:
        teacher_dir, student_dir = args.checkpoint, args.student
        if student_dir is None or args.held_out is None:
            parser.error("--checkpoint needs --student and --held-out")
        held_out_logs = sorted(args.held_out.glob("*.mcap"))
    teacher, student = load_checkpoint(teacher_dir), load_checkpoint(student_dir)
    train_logs = [Path(p) for p in teacher.stats.get("train_logs", [])]
    overlap = {p.resolve() for p in train_logs} & {p.resolve() for p in held_out_logs}
    if overlap:
        raise SystemExit(f"held-out logs the teacher trained on: {sorted(map(str, overlap))[:3]}")
    size = teacher.model.config.image_size
    val = load_clips(held_out_logs, OUT / "cache", size)
    train_clips = load_clips(train_logs, OUT / "cache", size)
    params = teacher.model.parameter_count() / 1e6
    print(
        f"teacher {teacher.path} ({teacher.sha256[:12]}), {params:.2f} M parameters, "
        f"cot visibility {teacher.model.config.fm_cot_visibility}; {len(train_clips)} training "
        f"clips; {len(val)} held-out clips from {len(held_out_logs)} logs of another seed, "
        f"{int(val.counterfactual_decision.sum())} counterfactual decision clips",
        flush=True,
    )

    figures: dict = {"latency": latency(teacher, student, val, args.latency_clips)}
    print_latency(figures["latency"])
    figures["training"] = training_throughput(train_clips, args.train_steps, args.preset)
    tr = figures["training"]
    print(
        f"\ntraining, {args.preset} preset: {tr['clips_per_s']:.1f} clips/s "
        f"({tr['step_s']:.2f} s per step of {tr['clips_per_step']:.0f} clips, "
        f"{tr['parameters_m']:.2f} M parameters)",
        flush=True,
    )
    no_camera = fit_no_camera(train_clips)
    figures["quality"] = evaluate(
        teacher,
        val,
        student=student,
        guidance_scales=(),
        no_camera=no_camera,
        image_ablations=IMAGE_ABLATIONS,
    )
    figures["headline"] = headline(figures["quality"], figures["latency"], train_minutes)
    print_quality(figures["quality"])
    print_headline(figures["headline"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({**figures["headline"], "details": figures}, indent=1))


ROWS = (
    ("teacher_cfg", "SI planner (CFG)"),
    ("student", "SI planner, distilled"),
    ("no_camera", "no-camera learned"),
    ("constant_velocity", "constant velocity"),
    ("constant_turn_rate", "constant turn rate"),
)


def _pct(value: float | None) -> str:
    return "   n/a" if value is None else f"{value:6.1%}"


def print_latency(lat: dict) -> None:
    print("\nper-clip latency (median, batch 1, 2 CPU threads)")
    print(
        f"  CoT decoding             {lat['cot']:8.1f} ms  ({lat['cot_tokens_mean']:.0f} tokens, "
        f"{lat['cot_ms_per_token']:.2f} ms/token, KV cache)"
    )
    print(f"  action head, CFG batched {lat['cfg_batched']:8.2f} ms  (cond + uncond in one pass)")
    print(f"  action head, CFG 2 passes{lat['cfg_two_passes']:8.2f} ms")
    print(f"  action head, distilled   {lat['distilled']:8.2f} ms  (one row)")
    print(
        f"  distilled / CFG 2 passes {lat['distilled_over_cfg_two_passes']:.2f} (target <= 0.55)  "
        f"distilled / CFG batched {lat['distilled_over_cfg_batched']:.2f}",
        flush=True,
    )


def print_quality(q: dict) -> None:
    print(f"\nheld-out quality ({q['clips']} clips, {q['logs']} logs)")
    print(f"  {'':24s} {'ADE@3s':>7s} {'ADE@5s':>7s} {'FDE@5s':>7s} {'intent':>7s} {'pairs':>7s}")
    for name, label in ROWS:
        if name not in q["displacement"]:
            continue
        m = q["displacement"][name]
        print(
            f"  {label:24s} {m['ade3']:7.2f} {m['ade5']:7.2f} {m['fde5']:7.2f} "
            f"{_pct(q['intent_accuracy'].get(name))} {_pct(q['pairs'][name]['accuracy'])}"
        )
    pairs = q["pairs"]["teacher_cfg"]
    print(
        f"  ({pairs['pairs']} counterfactual pairs; SI planner: intents right in "
        f"{_pct(pairs['intent_accuracy'])}, plans closer to their own future in "
        f"{_pct(pairs['plan_accuracy'])}; parse failures {q['intent']['parse_failure_rate']:.1%}, "
        f"span form forced by the decoding constraint {q['intent']['constrained_rate']:.1%})"
    )
    for family, score in pairs["per_family"].items():
        print(f"    {family:22s} {score['pairs']:3d} pairs {_pct(score['accuracy'])}")
    ablations = q.get("image_ablations")
    if ablations:
        print(
            f"\nimages ablated, on the {ablations['logs']} logs with counterfactual groups "
            f"({ablations['clips']} clips)"
        )
        names = [
            ("teacher_cfg", "SI planner"),
            ("teacher_cfg_images_zeros", "  images: black"),
            ("teacher_cfg_images_other_logs", "  images: another log's"),
            ("no_camera", "no-camera learned"),
            ("constant_velocity", "constant velocity"),
        ]
        for name, label in names:
            if name in ablations:
                row = ablations[name]
                print(
                    f"  {label:24s} ADE@5s {row['displacement']['ade5']:6.2f}  intent "
                    f"{_pct(row['intent_accuracy'])}  pairs {_pct(row['pairs']['accuracy'])}"
                )
    sweep = q.get("sweep", {})
    ceiling = sweep.get("labeler_ceiling")
    for name in ("teacher_cfg", "student"):
        s = sweep.get(name)
        if s is None:
            continue
        f = s["faithfulness"]
        print(
            f"  intent sweep {name:12s} faithful {f['macro']:.1%} macro (lon {f['macro_lon']:.1%}, "
            f"lat {f['macro_lat']:.1%}); MPED@5s {s['mped5_m']:.2f} m"
            + (f"; labeler ceiling {ceiling['macro']:.1%}" if ceiling else "")
        )
    r = q["roughness"]
    print(
        f"  plan roughness (mean |second difference|) {r['teacher_cfg']:.3f} m, logged futures "
        f"{r['logged_future']:.3f} m",
        flush=True,
    )


TARGETS = (
    ("pair_accuracy", ">=", 0.9, None),
    ("pair_accuracy_images_ablated", "<=", 0.6, None),
    ("pair_accuracy_no_camera", "<=", 0.6, None),
    ("intent_accuracy", ">=", 0.8, None),
    ("parse_failure_rate", "<=", 0.02, None),
    ("intent_span_constrained_rate", "<=", 0.02, None),
    ("ade5", "<=", 0.5, "ade5_cv"),
    ("ade5", "<=", 0.8, "ade5_no_camera"),
    ("intent_faithfulness", ">=", 0.9, None),
    ("action_head_ratio_distilled_vs_cfg", "<=", 0.55, None),
    ("train_minutes", "<=", 20.0, None),
)


def print_headline(h: dict) -> None:
    print("\ntargets (planner issue)")
    for key, op, bound, relative in TARGETS:
        value = h.get(key)
        limit = (
            bound
            if relative is None
            else (None if h.get(relative) is None else bound * h[relative])
        )
        if value is None or limit is None:
            print(f"  {key:38s}    n/a")
            continue
        met = value >= limit if op == ">=" else value <= limit
        where = f"{bound:g} x {relative}" if relative else f"{bound:g}"
        print(f"  {key:38s} {value:8.3f}  {op} {where:22s} {'met' if met else 'MISSED'}")
    for key, reference in (("student_ade5", "ade5"), ("student_pair_accuracy", "pair_accuracy")):
        value, ref = h.get(key), h.get(reference)
        if value is None or ref is None:
            print(f"  {key:38s}    n/a")
            continue
        gap = abs(value - ref) / max(abs(ref), 1e-9)
        verdict = "met" if gap <= 0.02 else "MISSED"
        print(f"  {key:38s} {value:8.3f}  within 2% of {reference} ({gap:.1%}) {verdict}")


if __name__ == "__main__":
    main()
