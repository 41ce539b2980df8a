"""Training, checkpoints, distillation and planning on real logs with the tiny preset."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from silog.log_reader import iter_raw_messages
from silog.logformat import topics
from silog.planner.batching import clip_inputs, observation_window
from silog.planner.bridge import parse_intent
from silog.planner.checkpoint import MANIFEST, WEIGHTS, CheckpointError, load_checkpoint
from silog.planner.config import PRESETS
from silog.planner.dataset import ClipArrays, load_clips
from silog.planner.distill import DistillConfig, distill
from silog.planner.inference import PlanSettings, StreamingPlanner
from silog.planner.manifest import with_digest
from silog.planner.sampling import decode_text
from silog.planner.train import train
from silog.replay.zenoh_config import free_loopback_port

SILOG = str(Path(sys.executable).with_name("silog"))
TINY = PRESETS["tiny"]


def run_silog(*args: str, check: bool = True, **kwargs) -> subprocess.CompletedProcess[str]:
    result = subprocess.run([SILOG, *args], capture_output=True, text=True, timeout=300, **kwargs)
    if check and result.returncode != 0:
        raise AssertionError(f"silog {' '.join(args)} failed:\n{result.stderr[-3000:]}")
    return result


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("planner")
    run_silog(
        "synth",
        "wod",
        "--out",
        str(root / "wod"),
        "--split",
        "training",
        "--sequences",
        "4",
        "--frames",
        "40",
        "--image-size",
        "160x178",
        "--seed",
        "3",
    )
    run_silog(
        "convert",
        "wod",
        str(root / "wod"),
        "--out",
        str(root / "logs"),
        "--annotator",
        "import",
        "--labels",
        str(root / "wod" / "training_silog_ground_truth.jsonl"),
    )
    return root / "logs"


@pytest.fixture(scope="module")
def clips(logs: Path, tmp_path_factory: pytest.TempPathFactory) -> ClipArrays:
    cache = tmp_path_factory.mktemp("cache")
    return load_clips(sorted(logs.glob("*.mcap")), cache, TINY.model.image_size)


@pytest.fixture(scope="module")
def teacher(clips: ClipArrays, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("teacher")
    train(clips, out, TINY.model, replace(TINY.train, epochs=3), preset="tiny")
    return out


def tiny_train(clips: ClipArrays, out: Path, epochs: int, **overrides) -> object:
    return train(
        clips, out, TINY.model, replace(TINY.train, epochs=epochs, **overrides), preset="tiny"
    )


def test_loss_decreases(clips: ClipArrays, tmp_path: Path) -> None:
    result = tiny_train(clips, tmp_path / "run", 8, val_fraction=0.25)
    first, last = result.epochs[0].train, result.epochs[-1].train
    # The text head starts near log(vocab) (small init, untied) and the scene summary added
    # to the text starts as noise, so 24 steps bring a steady, not a dramatic, fall.
    assert last["ar"] < 0.9 * first["ar"], (first, last)
    assert last["fm"] < first["fm"], (first, last)
    assert result.epochs[-1].val["ar_loss"] < result.epochs[0].val["ar_loss"]
    assert result.train_clips + result.val_clips == len(clips)


def test_seeded_training_is_deterministic_and_resumes_exactly(
    clips: ClipArrays, tmp_path: Path
) -> None:
    straight = tiny_train(clips, tmp_path / "a", 2)
    again = tiny_train(clips, tmp_path / "b", 2)
    assert straight.sha256 == again.sha256

    class Killed(Exception):
        pass

    def kill_after_first_epoch(report: object) -> None:
        raise Killed

    with pytest.raises(Killed):
        train(
            clips,
            tmp_path / "c",
            TINY.model,
            replace(TINY.train, epochs=2),
            preset="tiny",
            on_epoch=kill_after_first_epoch,
        )
    assert load_checkpoint(tmp_path / "c").sha256 != straight.sha256
    with pytest.raises(CheckpointError, match="same --epochs"):
        tiny_train(clips, tmp_path / "c", 3)
    resumed = tiny_train(clips, tmp_path / "c", 2)
    assert resumed.resumed_from_epoch == 1
    assert resumed.sha256 == straight.sha256
    other_seed = tiny_train(clips, tmp_path / "d", 2, seed=1)
    assert other_seed.sha256 != straight.sha256


def test_resume_refuses_other_data(clips: ClipArrays, teacher: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(teacher, out)
    half = clips.subset(np.arange(len(clips) // 2))
    with pytest.raises(CheckpointError, match="other data"):
        tiny_train(half, out, 4)


def test_checkpoint_round_trip_and_bad_files(teacher: Path, tmp_path: Path) -> None:
    loaded = load_checkpoint(teacher)
    assert (
        loaded.kind == "teacher" and loaded.tokenizer.vocab_size == loaded.model.config.vocab_size
    )
    assert loaded.data_hash and loaded.stats["epochs"]

    corrupt = tmp_path / "corrupt"
    shutil.copytree(teacher, corrupt)
    data = bytearray((corrupt / WEIGHTS).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (corrupt / WEIGHTS).write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="does not match"):
        load_checkpoint(corrupt)

    mismatched = tmp_path / "mismatched"
    shutil.copytree(teacher, mismatched)
    manifest = json.loads((mismatched / MANIFEST).read_text())
    manifest["model"]["d_model"] = 96
    manifest["model"]["n_heads"] = 4
    (mismatched / MANIFEST).write_text(json.dumps(manifest))
    # Edited by hand: the manifest's own hash no longer matches ...
    with pytest.raises(CheckpointError, match="manifest_sha256: does not match"):
        load_checkpoint(mismatched)
    # ... and re-hashed (a writer's bug, say), the weights are checked against the config.
    (mismatched / MANIFEST).write_text(json.dumps(with_digest(manifest)))
    with pytest.raises(CheckpointError, match="do not match the config"):
        load_checkpoint(mismatched)

    unknown_field = tmp_path / "unknown"
    shutil.copytree(teacher, unknown_field)
    manifest = json.loads((unknown_field / MANIFEST).read_text())
    manifest["model"]["wings"] = 2
    (unknown_field / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match=r"model\.wings: unknown field"):
        load_checkpoint(unknown_field)

    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / MANIFEST).write_text("{not json")
    (tmp_path / "garbage" / WEIGHTS).write_bytes(b"\x00" * 16)
    with pytest.raises(CheckpointError, match="not JSON"):
        load_checkpoint(tmp_path / "garbage")
    with pytest.raises(CheckpointError, match="not a planner checkpoint"):
        load_checkpoint(tmp_path)


def test_streaming_planner_is_deterministic_and_forced_intents_apply(
    clips: ClipArrays, teacher: Path
) -> None:
    checkpoint = load_checkpoint(teacher)
    settings = PlanSettings.from_checkpoint(checkpoint)
    first = list(StreamingPlanner(checkpoint, settings).plan_log(clips, 0))
    second = list(StreamingPlanner(checkpoint, settings).plan_log(clips, 0))
    assert [p.frame_name for p in first] == [
        clips.frame_names[i] for i in np.flatnonzero(clips.log_index == 0)
    ]
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.trajectory, b.trajectory)
        assert a.cot_text == b.cot_text
    forced = StreamingPlanner(
        checkpoint, replace(settings, forced_intent="turning_left", sweep=True)
    )
    for plan in forced.plan_log(clips, 0):
        assert plan.intent_name == "turning_left" and plan.forced_intent
        assert plan.sweep is not None and plan.sweep.shape == (20, 20, 2)
        # The sweep row of the forced intent is the forced plan (same noise, same scene).
        np.testing.assert_allclose(plan.sweep[5], plan.trajectory, atol=1e-4)


def test_streaming_observation_window_is_the_training_one(clips: ClipArrays, teacher: Path) -> None:
    """The planner's own history of frames, clip after clip, is exactly the window training
    reads out of the clip arrays (this clip, then the clips 0.5 s and 1 s before)."""
    checkpoint = load_checkpoint(teacher)
    planner = StreamingPlanner(checkpoint, PlanSettings.from_checkpoint(checkpoint))
    frames = checkpoint.model.config.observation_frames
    rows = np.flatnonzero(clips.log_index == 0)
    rows = rows[np.argsort(clips.clip_index[rows])]
    for position, index in enumerate(rows):
        streamed = planner.observation_window(clips, int(index))
        expected = observation_window(clips, np.array([index]), frames)
        np.testing.assert_array_equal(streamed, expected)
        # The first clip repeats itself; later ones show their predecessor.
        earlier = rows[max(position - 1, 0)]
        np.testing.assert_array_equal(streamed[0, 1], clips.images[earlier])


def test_decoded_chains_of_thought_always_end_in_a_span(clips: ClipArrays, teacher: Path) -> None:
    """A barely trained planner still ends every CoT with a parseable span, and says where the
    decoding constraint had to force it."""
    checkpoint = load_checkpoint(teacher)
    plans = list(
        StreamingPlanner(checkpoint, PlanSettings.from_checkpoint(checkpoint)).plan_log(clips, 0)
    )
    assert all(p.parse_ok for p in plans)
    assert all(p.cot_text.endswith("</INTENT>") for p in plans)
    assert any(p.constrained for p in plans)  # 3 tiny epochs have not learned the form


def test_the_scene_intent_prior_weighs_the_perception_in_the_intent_name(
    clips: ClipArrays, teacher: Path
) -> None:
    checkpoint = load_checkpoint(teacher)
    model, tokenizer, config = (
        checkpoint.model.eval(),
        checkpoint.tokenizer,
        checkpoint.model.config,
    )
    rows = np.arange(min(8, len(clips)))
    inputs = clip_inputs(clips, rows, tokenizer, config, np.full(len(rows), config.uncond_index))

    def decoded_intents(weight: float) -> tuple[list[int], torch.Tensor]:
        with torch.no_grad():
            state = model.encode_prefix(inputs)
            decoded = decode_text(model, state, tokenizer, scene_intent_prior=weight)
        names = [parse_intent(tokenizer.decode(ids)).index for ids in decoded.ids]
        return names, state.scene_logits

    text_only, scene_logits = decoded_intents(0.0)
    # An overwhelming weight leaves the choice to the scene-intent head alone, whatever the text
    # says; a barely trained text does not agree with it on every clip, so both can be told apart.
    perception, _ = decoded_intents(1e4)
    assert perception == scene_logits.argmax(dim=-1).tolist()
    assert perception != text_only


def test_temperature_zero_plans_do_not_depend_on_the_noise_seed(
    clips: ClipArrays, teacher: Path
) -> None:
    checkpoint = load_checkpoint(teacher)

    def trajectories(temperature: float, seed: int) -> np.ndarray:
        settings = PlanSettings.from_checkpoint(checkpoint, temperature=temperature, seed=seed)
        return np.stack(
            [p.trajectory for p in StreamingPlanner(checkpoint, settings).plan_log(clips, 0)]
        )

    np.testing.assert_array_equal(trajectories(0.0, 0), trajectories(0.0, 1))
    assert not np.allclose(trajectories(1.0, 0), trajectories(1.0, 1))


def test_distill_never_compares_on_logs_it_trained_on(logs: Path, teacher: Path) -> None:
    train_log = load_checkpoint(teacher).stats["train_logs"][0]
    result = run_silog(
        "distill", "--teacher", str(teacher), "--out", str(teacher.parent / "student-overlap"),
        "--held-out", train_log, check=False,
    )  # fmt: skip
    assert result.returncode == 1
    assert "held-out logs the teacher or the student trains on" in " ".join(result.stderr.split())


def test_distillation_learns_and_keeps_the_teacher(
    clips: ClipArrays, teacher: Path, tmp_path: Path
) -> None:
    checkpoint = load_checkpoint(teacher)
    before = {k: v.clone() for k, v in checkpoint.model.state_dict().items()}
    result = distill(
        checkpoint,
        clips,
        clips.subset(np.arange(8)),
        tmp_path / "student",
        DistillConfig(epochs=6, batch_size=4, window_clips=2),
    )
    # The student reproduces the teacher's CFG field. Its warm start (w e_c - (w - 1) e_u) is
    # exact where the field is linear in the intent bias, as a barely trained teacher's is (its
    # plan is the prototype head's reading of the bias), so the loss starts near zero; a student
    # that read the wrong bias or a broken path would sit at the field's scale (~1).
    losses = [e.loss for e in result.epochs]
    assert all(np.isfinite(losses)) and losses[-1] < 1e-3, losses
    student = load_checkpoint(tmp_path / "student")
    assert student.distilled
    for name, value in before.items():  # everything of the teacher is frozen
        torch.testing.assert_close(student.model.state_dict()[name], value)
    settings = PlanSettings.from_checkpoint(student, distilled=True)
    plans = list(StreamingPlanner(student, settings).plan_log(clips, 0))
    assert all(np.isfinite(p.trajectory).all() for p in plans)


def test_plan_command_writes_a_new_log_with_the_originals_untouched(
    logs: Path, teacher: Path, tmp_path: Path
) -> None:
    log = sorted(logs.glob("*.mcap"))[0]
    before = log.read_bytes()
    out = tmp_path / "planned"
    result = run_silog(
        "plan",
        str(log),
        "--checkpoint",
        str(teacher),
        "--run",
        "t1",
        "--out",
        str(out),
        "--intent-sweep",
        "--cache-dir",
        str(tmp_path / "cache"),
        "--json",
    )
    summary = json.loads(result.stdout)
    assert summary["clips"] == 8 and 0.0 <= summary["parse_failure_rate"] <= 1.0
    assert log.read_bytes() == before
    original = [(c.topic, m.log_time, m.data) for _, c, m in iter_raw_messages(log)]
    planned = [(c.topic, m.log_time, m.data) for _, c, m in iter_raw_messages(out / log.name)]
    assert [m for m in planned if not m[0].startswith("/plan/")] == original
    plan_topics = {m[0] for m in planned if m[0].startswith("/plan/")}
    assert plan_topics == {
        topics.plan_trajectory_topic("t1"),
        topics.plan_path_topic("t1"),
        topics.plan_reasoning_topic("t1"),
        topics.plan_sweep_topic("t1"),
    }
    bad = run_silog(
        "plan",
        str(log),
        "--checkpoint",
        str(teacher),
        "--run",
        "t2",
        "--out",
        str(out),
        "--distilled",
        "--cache-dir",
        str(tmp_path / "cache"),
        check=False,
    )
    assert bad.returncode == 1 and "not a distilled checkpoint" in bad.stderr
    bad = run_silog(
        "plan",
        str(log),
        "--checkpoint",
        str(tmp_path),
        "--run",
        "t3",
        "--out",
        str(out),
        check=False,
    )
    assert bad.returncode == 1 and "not a planner checkpoint" in bad.stderr


def test_data_parallel_training_with_two_processes(logs: Path, tmp_path: Path) -> None:
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [
            str(torchrun),
            "--nnodes",
            "1",
            "--nproc_per_node",
            "2",
            "--master_addr",
            "127.0.0.1",
            "--master_port",
            str(free_loopback_port()),
            SILOG,
            "train",
            str(logs),
            "--out",
            str(tmp_path / "ddp"),
            "--preset",
            "tiny",
            "--epochs",
            "1",
            "--cache-dir",
            str(tmp_path / "cache"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout)
    checkpoint = load_checkpoint(Path(summary["checkpoint"]))
    assert checkpoint.stats["world_size"] == 2
    assert np.isfinite(checkpoint.stats["epochs"][0]["train"]["loss"])


def plan_trajectories(path: Path, run: str) -> dict[str, np.ndarray]:
    from silog.schema_decoder import SchemaDecoder

    decoder = SchemaDecoder()
    found = {}
    for schema, _, message in iter_raw_messages(path, topics=[topics.plan_trajectory_topic(run)]):
        plan = decoder.decode(schema.name, schema.data.decode(), message.data)
        found[plan.frame_name] = np.stack([plan.trajectory.pos_x, plan.trajectory.pos_y], axis=1)
    return found


def test_live_planning_in_a_replay_matches_offline_planning(
    logs: Path, teacher: Path, tmp_path: Path
) -> None:
    from tests.replay_helpers import replay_command, start_recorder

    log = sorted(logs.glob("*.mcap"))[1]
    run_silog(
        "plan",
        str(log),
        "--checkpoint",
        str(teacher),
        "--run",
        "live",
        "--out",
        str(tmp_path / "offline"),
        "--cache-dir",
        str(tmp_path / "cache"),
    )
    port = free_loopback_port()
    recorded = tmp_path / "recorded.mcap"
    recorder = start_recorder("silog/plan", recorded, port, "--idle", "10")
    played = subprocess.run(
        [
            *replay_command(log, "silog/plan", port, "--rate", "20", "--json"),
            "--plan",
            "--checkpoint",
            str(teacher),
            "--exclude",
            "^/camera/",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert played.returncode == 0, played.stderr[-3000:]
    assert json.loads(played.stdout)["plan"]["clips"] == 8
    assert recorder.wait(timeout=60) == 0
    said = recorder.stderr.read()
    print(said.strip().splitlines()[-1])
    assert "messages recorded" in said and "missing" not in said, said  # nothing lost
    live = plan_trajectories(recorded, "live")
    offline = plan_trajectories(tmp_path / "offline" / log.name, "live")
    assert len(live) == 8 and live.keys() == offline.keys()
    for name, trajectory in offline.items():  # same clips, memory, noise: the same plans
        np.testing.assert_allclose(live[name], trajectory, atol=1e-5)
    recorded_topics = {c.topic for _, c, _ in iter_raw_messages(recorded)}
    assert not any(t.startswith("/camera/") for t in recorded_topics)  # --exclude still holds
    assert topics.plan_reasoning_topic("live") in recorded_topics
    sequences: dict[str, list[int]] = {}
    for _, channel, message in iter_raw_messages(recorded):
        sequences.setdefault(channel.topic, []).append(message.sequence)
    for topic in (topics.plan_trajectory_topic("live"), topics.plan_reasoning_topic("live")):
        assert sequences[topic] == list(range(8)), topic  # each plan topic its own count


def test_train_on_an_index_query(logs: Path, clips: ClipArrays, tmp_path: Path) -> None:
    run_silog("index", "build", str(logs), "--index", str(tmp_path / "idx"))
    expression = "clip_index < 4"
    result = run_silog(
        "train",
        "--logs",
        str(logs),
        "--query",
        expression,
        "--index",
        str(tmp_path / "idx"),
        "--out",
        str(tmp_path / "q"),
        "--preset",
        "tiny",
        "--epochs",
        "1",
        "--cache-dir",
        str(tmp_path / "cache"),
        "--json",
    )
    summary = json.loads(result.stdout)
    assert summary["train_clips"] + summary["val_clips"] == int((clips.clip_index < 4).sum())
    bad = run_silog(
        "train",
        "--logs",
        str(logs),
        "--query",
        "no_such_column = 1",
        "--index",
        str(tmp_path / "idx"),
        "--out",
        str(tmp_path / "q2"),
        "--preset",
        "tiny",
        "--cache-dir",
        str(tmp_path / "cache"),
        check=False,
    )
    assert bad.returncode == 2 and "--query" in bad.stderr
    for command in ("train", "distill", "plan"):
        assert run_silog(command, "--help").returncode == 0


def test_vision_prestage_trains_only_the_encoder_and_its_head(clips: ClipArrays) -> None:
    from silog.planner.tokenizer import WordTokenizer
    from silog.planner.train import build_model, train_tokenizer
    from silog.planner.vision_prestage import pretrain_vision

    tokenizer: WordTokenizer = train_tokenizer(clips)
    model = build_model(TINY.model, tokenizer, clips, seed=0)
    before = {name: p.detach().clone() for name, p in model.named_parameters()}
    steps: list[tuple[int, float]] = []
    config = replace(TINY.train, vision_prestage_steps=40)
    last = pretrain_vision(
        model, clips, config, torch.device("cpu"), lambda s, n, loss, rate: steps.append((s, loss))
    )
    assert [s for s, _ in steps] == list(range(1, 41)) and last == steps[-1][1]
    assert np.mean([loss for _, loss in steps[-5:]]) < np.mean([loss for _, loss in steps[:5]])
    trained = ("vision.", "past_in.", "past_step", "perception.", "scene_intent_head.")
    for name, parameter in model.named_parameters():
        moved = not torch.equal(parameter.detach(), before[name])
        if name.startswith(trained):
            continue
        assert not moved, f"{name} changed in the pre-stage"
    assert not torch.equal(model.perception.weight, before["perception.weight"])
    assert all(p.grad is None for p in model.parameters())
    # No steps: nothing changes and nothing is reported.
    untouched = build_model(TINY.model, tokenizer, clips, seed=0)
    zero = replace(TINY.train, vision_prestage_steps=0)
    assert np.isnan(pretrain_vision(untouched, clips, zero, torch.device("cpu")))


def test_the_trajectory_prior_is_the_no_camera_ridge(clips: ClipArrays) -> None:
    from silog.eval.no_camera import features
    from silog.planner.evaluation import fit_no_camera
    from silog.planner.tokenizer import WordTokenizer
    from silog.planner.train import build_model, train_tokenizer

    tokenizer: WordTokenizer = train_tokenizer(clips)
    model = build_model(TINY.model, tokenizer, clips, seed=0)
    rows = np.flatnonzero(clips.has_future)
    past = torch.from_numpy(clips.past[rows]).float()
    raw = torch.from_numpy(features(clips.past[rows], clips.route[rows])).float()
    with torch.no_grad():
        prior = model.prior_trajectory(past, raw).numpy()
        cv = model.constant_velocity(past).numpy()
    future = clips.future[rows]

    def ade(plan: np.ndarray) -> float:
        return float(np.linalg.norm(plan - future, axis=-1).mean())

    # The prior is fitted on these clips, so it must do better than constant velocity on them,
    # and it is the no-camera baseline's own fit (to float32 and the baselines' CV convention).
    assert ade(prior) < ade(cv)
    baseline = fit_no_camera(clips).predict_trajectory(clips.past[rows], clips.route[rows])
    assert abs(ade(prior) - ade(baseline)) < 0.02 * ade(baseline)
