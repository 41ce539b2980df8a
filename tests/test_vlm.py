"""The ``vlm`` annotator against a real HTTP server on 127.0.0.1 that scripts its replies."""

from __future__ import annotations

import base64
import io
import json
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from silog.annotate.intents import rule_intent
from silog.annotate.label import label_clips
from silog.annotate.meta_actions import label_meta_actions
from silog.annotate.vlm import VlmAnnotator
from silog.annotate.vlm_answer import InvalidAnswer, parse_answer
from silog.annotate.vlm_client import FRAME_HEADER
from silog.annotate.vlm_config import VlmConfig, VlmError
from silog.annotate.vlm_images import stitch_front3
from silog.annotate.vlm_prompt import build_prompt
from silog.logformat.clips import ClipInput
from silog.logformat.taxonomy import INTENTS
from silog.logformat.trajectory import TrajectoryStates

# --- a scripted chat-completions server ----------------------------------------------------


@dataclass(frozen=True)
class Reply:
    content: str | None = None  # the assistant message, for a 200
    status: int = 200
    delay_s: float = 0.0
    raw: bytes | None = None  # a body sent as is, instead of a chat-completions reply


def answer(intent: str, **extra: Any) -> str:
    record = {
        "intent": intent,
        "confidence": "high",
        "rationale": "The plan follows the lane.",
        "coherent_with_cot": True,
        "cot": {
            "perceive": "A two-lane road.",
            "predict": "Traffic stays clear.",
            "judge": "Low risk.",
            "plan": "Keep the lane.",
        },
        "vqa": [
            {"category": "existence", "question": "Is there a car ahead?", "answer": "No."},
            {"category": "counting", "question": "How many lanes?", "answer": "Two."},
        ],
    }
    record.update(extra)
    return json.dumps(record)


GOOD = Reply(answer("lane_keeping"))


@dataclass
class Recorded:
    frame: str | None
    headers: dict[str, str]  # names in lower case: HTTP header names are case-insensitive
    payload: dict[str, Any]


@dataclass
class ScriptedServer:
    """Replies per frame (the annotator's frame header): the k-th request for a frame gets the
    k-th scripted reply, the last one repeating. Tracks requests and the peak in flight."""

    url: str = ""
    scripts: dict[str, list[Reply]] = field(default_factory=dict)
    default: Reply = GOOD
    requests: list[Recorded] = field(default_factory=list)
    in_flight: int = 0
    max_in_flight: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, frame: str) -> int:
        with self.lock:
            return sum(1 for r in self.requests if r.frame == frame)

    def take(self, recorded: Recorded) -> Reply:
        with self.lock:
            seen = sum(1 for r in self.requests if r.frame == recorded.frame)
            self.requests.append(recorded)
            self.in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self.in_flight)
        script = self.scripts.get(recorded.frame or "", [self.default])
        return script[min(seen, len(script) - 1)]

    def done(self) -> None:
        with self.lock:
            self.in_flight -= 1


def handler_for(server: ScriptedServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:
            body = self.rfile.read(int(self.headers.get("Content-Length", "0")))
            recorded = Recorded(
                self.headers.get(FRAME_HEADER),
                {k.lower(): v for k, v in self.headers.items()},
                json.loads(body),
            )
            reply = server.take(recorded)
            try:
                time.sleep(reply.delay_s)
                self._send(self.path, reply)
            except OSError:  # the client gave up (timeout) and closed the connection
                pass
            finally:
                server.done()

        def _send(self, path: str, reply: Reply) -> None:
            if path != "/v1/chat/completions":
                reply = Reply(status=404, raw=b'{"error": "no such route"}')
            if reply.raw is not None:
                data = reply.raw
            else:
                message = {"role": "assistant", "content": reply.content}
                data = json.dumps({"choices": [{"index": 0, "message": message}]}).encode()
            self.send_response(reply.status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, format: str, *args: Any) -> None:  # keep the test output quiet
            pass

    return Handler


@pytest.fixture(autouse=True)
def no_proxies(monkeypatch: pytest.MonkeyPatch) -> None:
    # A proxy from the environment would swallow requests meant for 127.0.0.1.
    for name in ("http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(name, raising=False)
        monkeypatch.delenv(name.upper(), raising=False)


@pytest.fixture
def server() -> Iterator[ScriptedServer]:
    scripted = ScriptedServer()
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler_for(scripted))
    httpd.daemon_threads = True
    scripted.url = f"http://127.0.0.1:{httpd.server_address[1]}/v1"
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.02})
    thread.start()
    try:
        yield scripted
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join()


def config(server: ScriptedServer, **overrides: Any) -> VlmConfig:
    settings: dict[str, Any] = {
        "base_url": server.url,
        "model": "test-vlm",
        "timeout_s": 5.0,
        "retries": 2,
        "backoff_s": 0.01,
    }
    settings.update(overrides)
    return VlmConfig(**settings)


# --- clips ---------------------------------------------------------------------------------


def jpeg(width: int, height: int, color: tuple[int, int, int]) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", (width, height), color).save(buffer, "JPEG")
    return buffer.getvalue()


FRONT3 = {
    "front_left": jpeg(64, 48, (200, 0, 0)),
    "front": jpeg(64, 48, (0, 200, 0)),
    "front_right": jpeg(64, 48, (0, 0, 200)),
}
PAST_T = np.arange(-15, 1) * 0.25  # 16 past points ending at the current instant
FUTURE_T = np.arange(1, 21) * 0.25  # 20 future points at 4 Hz


def straight(speed: float) -> tuple[TrajectoryStates, TrajectoryStates]:
    return (
        TrajectoryStates(pos_x=speed * PAST_T, pos_y=0 * PAST_T),
        TrajectoryStates(pos_x=speed * FUTURE_T, pos_y=0 * FUTURE_T),
    )


def left_turn(speed: float = 5.0, radius: float = 12.0) -> tuple[TrajectoryStates, ...]:
    theta = speed * FUTURE_T / radius
    return (
        TrajectoryStates(pos_x=speed * PAST_T, pos_y=0 * PAST_T),
        TrajectoryStates(pos_x=radius * np.sin(theta), pos_y=radius * (1 - np.cos(theta))),
    )


def make_clip(
    index: int,
    motion: tuple[TrajectoryStates, ...] | None = None,
    images: dict[str, bytes] | None = None,
    route: str = "GO_STRAIGHT",
) -> ClipInput:
    past, future = motion if motion is not None else straight(6.0)
    return ClipInput(
        sequence_id="seq",
        frame_name=f"seq-{index * 5:03d}",
        frame_index=index * 5,
        clip_index=index,
        previous_frame_name=f"seq-{(index - 1) * 5:03d}" if index else None,
        route_command=route,
        past=past,
        future=future,
        front_images=FRONT3 if images is None else images,
    )


def item(clip: ClipInput) -> tuple[Any, ...]:
    actions = label_meta_actions(
        clip.past.pos_x, clip.past.pos_y, clip.future.pos_x, clip.future.pos_y
    )
    return clip, actions, rule_intent(actions, clip.route_command)


def user_parts(recorded: Recorded) -> tuple[str, list[dict[str, Any]]]:
    system, user = recorded.payload["messages"]
    assert system["role"] == "system" and user["role"] == "user"
    texts = [p["text"] for p in user["content"] if p["type"] == "text"]
    images = [p for p in user["content"] if p["type"] == "image_url"]
    assert len(texts) == 1
    return texts[0], images


def decode_data_url(part: dict[str, Any]) -> Image.Image:
    prefix = "data:image/jpeg;base64,"
    url = part["image_url"]["url"]
    assert url.startswith(prefix)
    image = Image.open(io.BytesIO(base64.b64decode(url[len(prefix) :])))
    assert image.format == "JPEG"
    return image


# --- tests ---------------------------------------------------------------------------------


def test_request_payload_and_a_good_answer(server: ScriptedServer) -> None:
    clip, actions, rule = item(make_clip(0))
    proposal = VlmAnnotator(config(server)).annotate(clip, actions, rule)

    assert proposal.intent == "lane_keeping" and proposal.confidence == 0.9
    assert proposal.source is None  # the VLM itself answered
    assert proposal.cot.plan == "Keep the lane." and len(proposal.vqa) == 2
    (recorded,) = server.requests
    payload = recorded.payload
    assert payload["model"] == "test-vlm" and payload["temperature"] == 0.0
    assert payload["response_format"] == {"type": "json_object"}
    assert "authorization" not in recorded.headers  # no key configured
    assert recorded.frame == clip.frame_name
    text, images = user_parts(recorded)
    facts = actions.facts
    for expected in (
        f"longitudinal_action: {actions.longitudinal}",
        f"lateral_action: {actions.lateral}",
        f"start_speed: {facts.start_speed:.1f} m/s",
        f"end_speed: {facts.end_speed:.1f} m/s",
        f"heading_change: {facts.heading_change_deg:+.1f} deg",
        f"total_distance: {facts.distance:.1f} m",
        f"lateral_displacement: {facts.lateral_displacement:+.1f} m",
        f"candidate_intent: {rule.intent}",
        f"reason: {rule.reason}",
        "needs_llm: true",
        "HARD CONSTRAINTS",
    ):
        assert expected in text
    assert all(f"- {intent}: " in text for intent in INTENTS)
    (image_part,) = images
    assert decode_data_url(image_part).size == (192, 48)  # three 64x48 cameras side by side


def test_authorization_header_only_with_a_key(server: ScriptedServer, tmp_path: Path) -> None:
    cfg = config(server, api_key="sk-secret-123", cache_dir=tmp_path)
    clip, actions, rule = item(make_clip(0))
    VlmAnnotator(cfg).annotate(clip, actions, rule)
    assert server.requests[-1].headers["authorization"] == "Bearer sk-secret-123"
    assert "sk-secret" not in repr(cfg)
    assert all("sk-secret" not in p.read_text() for p in tmp_path.iterdir())


def test_retries_timeouts_and_fallbacks(server: ScriptedServer) -> None:
    clips = [make_clip(i) for i in range(7)]
    frames = [c.frame_name for c in clips]
    bad_vqa = [
        {"category": "motion", "question": "Is the ego moving?", "answer": "Yes."},
        {"category": "colour", "question": "Sky colour?", "answer": "Blue."},
        {"category": "counting", "question": "How many cars?"},
        "not a pair",
    ]
    server.scripts = {
        frames[0]: [Reply("```json\n" + answer("following", vqa=bad_vqa) + "\n```")],
        frames[1]: [Reply('{"intent": "lane_keeping", "confid'), GOOD],
        frames[2]: [Reply(answer("flying"))],
        frames[3]: [Reply(answer("cruising"), delay_s=1.0), GOOD],
        frames[4]: [Reply(status=500, raw=b"overloaded"), GOOD],
        frames[5]: [Reply(status=400, raw=b'{"error": "bad request"}')],
        frames[6]: [Reply(status=429, raw=b"slow down"), Reply(answer("yielding"))],
    }
    annotator = VlmAnnotator(config(server, timeout_s=0.3, retries=2))
    proposals = annotator.annotate_batch([item(c) for c in clips])

    assert [p.intent for p in proposals] == [
        "following",
        "lane_keeping",
        "lane_keeping",  # rules: steady at 6 m/s
        "lane_keeping",
        "lane_keeping",
        "lane_keeping",  # rules
        "yielding",
    ]
    assert [p.source for p in proposals] == [None, None, "rules", None, None, "rules", None]
    assert [p.category for p in proposals[0].vqa] == ["motion"]  # bad pairs dropped, rest kept
    assert [server.count(f) for f in frames] == [1, 2, 3, 2, 2, 1, 2]
    stats = annotator.stats()
    assert stats["requests"] == 13 and stats["retries"] == 6
    assert stats["failures"] == 2 and stats["cache_hits"] == 0
    errors = dict(stats["errors"])
    assert set(errors) == {frames[2], frames[5]}
    assert "unknown intent 'flying'" in errors[frames[2]] and "3 tries" in errors[frames[2]]
    assert errors[frames[5]].startswith("HTTP 400") and "bad request" in errors[frames[5]]


def test_a_reply_always_too_slow_falls_back(server: ScriptedServer) -> None:
    clip, actions, rule = item(make_clip(0))
    server.scripts = {clip.frame_name: [Reply(answer("cruising"), delay_s=1.0)]}
    annotator = VlmAnnotator(config(server, timeout_s=0.3, retries=1))
    proposal = annotator.annotate(clip, actions, rule)
    assert proposal.source == "rules" and proposal.intent == rule.intent
    ((frame, error),) = annotator.stats()["errors"]
    assert frame == clip.frame_name and "timed out" in error


def test_failed_requests_and_bad_answers_share_one_budget(server: ScriptedServer) -> None:
    clip, actions, rule = item(make_clip(0))
    overloaded = Reply(status=503, raw=b"busy")
    server.scripts = {clip.frame_name: [overloaded, Reply(answer("flying")), overloaded, GOOD]}
    annotator = VlmAnnotator(config(server, retries=2))
    assert annotator.annotate(clip, actions, rule).source == "rules"
    assert server.count(clip.frame_name) == 3  # 503, a bad answer, 503: three tries in all
    stats = annotator.stats()
    assert stats["requests"] == 3 and stats["retries"] == 2
    ((_, error),) = stats["errors"]
    assert error == "3 tries failed, last: HTTP 503: busy"


def test_a_server_that_is_down_falls_back() -> None:
    import socket

    with socket.socket() as probe:  # a loopback port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    clip, actions, rule = item(make_clip(0))
    cfg = VlmConfig(base_url=f"http://127.0.0.1:{port}/v1", model="m", retries=1, timeout_s=2.0)
    annotator = VlmAnnotator(cfg)
    proposal = annotator.annotate(clip, actions, rule)
    assert proposal.source == "rules" and proposal.intent == rule.intent
    stats = annotator.stats()
    assert stats["requests"] == 2 and stats["retries"] == 1 and stats["failures"] == 1
    ((_, error),) = stats["errors"]
    assert error.startswith("2 tries failed, last: APIConnectionError") and "refused" in error


def test_concurrency_limit_and_input_order(server: ScriptedServer) -> None:
    clips = [make_clip(i) for i in range(6)]
    intents = ["cruising", "following", "yielding", "merging", "braking", "waiting"]
    server.scripts = {
        c.frame_name: [Reply(answer(intent), delay_s=0.15 + 0.05 * (i % 2))]
        for i, (c, intent) in enumerate(zip(clips, intents, strict=True))
    }
    annotator = VlmAnnotator(config(server, concurrency=2))
    proposals = annotator.annotate_batch([item(c) for c in clips])
    assert [p.intent for p in proposals] == intents
    assert server.max_in_flight == 2


def test_cache_makes_a_rerun_free(server: ScriptedServer, tmp_path: Path) -> None:
    clips = [make_clip(i) for i in range(3)]
    server.scripts = {clips[2].frame_name: [Reply(status=400, raw=b"no")]}
    cfg = config(server, cache_dir=tmp_path / "cache")
    first = VlmAnnotator(cfg).annotate_batch([item(c) for c in clips])
    assert len(server.requests) == 3
    files = sorted((tmp_path / "cache").glob("*.json"))
    # Only successful answers are cached: the 400 clip has no entry.
    assert [f.name.split(".")[0] for f in files] == [clips[0].frame_name, clips[1].frame_name]

    rerun = VlmAnnotator(cfg)
    assert rerun.annotate_batch([item(c) for c in clips[:2]]) == first[:2]
    assert len(server.requests) == 3  # zero new requests
    assert rerun.stats()["cache_hits"] == 2 and rerun.stats()["requests"] == 0

    files[0].write_text('{"intent": "cruis')  # a torn or corrupt entry
    again = VlmAnnotator(cfg)
    assert again.annotate_batch([item(c) for c in clips[:2]]) == first[:2]
    assert len(server.requests) == 4 and again.stats()["cache_hits"] == 1
    assert json.loads(files[0].read_text())["intent"] == "lane_keeping"  # overwritten
    assert not list((tmp_path / "cache").glob("*.tmp"))


def test_a_different_model_misses_the_cache(server: ScriptedServer, tmp_path: Path) -> None:
    clip = item(make_clip(0))
    VlmAnnotator(config(server, cache_dir=tmp_path)).annotate(*clip)
    VlmAnnotator(config(server, cache_dir=tmp_path, model="other")).annotate(*clip)
    assert len(server.requests) == 2 and len(list(tmp_path.iterdir())) == 2


def test_clips_without_kinematics_or_images_are_still_asked(server: ScriptedServer) -> None:
    past, future = straight(6.0)
    short = TrajectoryStates(pos_x=future.pos_x[:5], pos_y=future.pos_y[:5])
    clip = make_clip(0, motion=(past, short), images={})
    assert not clip.has_future
    proposal = VlmAnnotator(config(server)).annotate(clip, None, None)
    assert proposal.intent == "lane_keeping"
    text, images = user_parts(server.requests[0])
    assert images == []
    assert "unavailable" in text and "NO camera image" in text and '"vqa": []' in text


def test_from_env(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in (
        "SILOG_VLM_BASE_URL",
        "OPENAI_BASE_URL",
        "SILOG_VLM_MODEL",
        "SILOG_VLM_API_KEY",
        "OPENAI_API_KEY",
    ):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(VlmError, match="SILOG_VLM_BASE_URL"):
        VlmConfig.from_env()
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:9/v1/")
    with pytest.raises(ValueError, match="SILOG_VLM_MODEL"):
        VlmConfig.from_env()
    monkeypatch.setenv("SILOG_VLM_MODEL", "qwen")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-fallback")
    cfg = VlmConfig.from_env(concurrency=8)
    assert (cfg.base_url, cfg.model, cfg.api_key, cfg.concurrency) == (
        "http://127.0.0.1:9/v1",
        "qwen",
        "sk-fallback",
        8,
    )
    monkeypatch.setenv("SILOG_VLM_BASE_URL", "http://127.0.0.1:10/v1")
    monkeypatch.setenv("SILOG_VLM_API_KEY", "sk-own")
    cfg = VlmConfig.from_env(model="override")
    assert (cfg.base_url, cfg.model, cfg.api_key) == (
        "http://127.0.0.1:10/v1",
        "override",
        "sk-own",
    )
    with pytest.raises(VlmError, match="unknown VLM settings"):
        VlmConfig.from_env(colour="blue")


def test_stitch_front3() -> None:
    tall = jpeg(80, 60, (90, 90, 90))  # taller than the others: scaled to their height
    stitched = Image.open(io.BytesIO(stitch_front3({**FRONT3, "front_left": tall})))
    assert stitched.size == (192, 48)
    assert stitched.getpixel((96, 24))[1] > 150  # front (green) in the middle
    assert stitched.getpixel((180, 24))[2] > 150  # front_right (blue) on the right
    small = Image.open(io.BytesIO(stitch_front3(FRONT3, max_width=100)))
    assert small.size == (100, 25)
    assert small.getpixel((10, 12))[0] > 150 and small.getpixel((90, 12))[2] > 150  # in thirds
    only_front = Image.open(io.BytesIO(stitch_front3({"front": FRONT3["front"]})))
    assert only_front.size == (64, 48)
    assert stitch_front3({}) == b""
    with pytest.raises(ValueError, match="camera front"):
        stitch_front3({"front": b"not a jpeg"})


def test_parse_answer() -> None:
    parsed = parse_answer("Sure:\n" + answer("merging", confidence="Medium"))
    assert parsed.intent == "merging" and parsed.proposal().confidence == 0.6
    assert parse_answer(answer("merging", coherent_with_cot=False)).proposal().confidence == 0.3
    assert parse_answer(answer("merging", vqa="none")).vqa == ()
    for bad in (
        answer("merging", confidence="certain"),
        answer("merging", cot={"perceive": "x", "predict": "y", "judge": "z"}),
        "[1, 2]",
        "no json here",
    ):
        with pytest.raises(InvalidAnswer):
            parse_answer(bad)


def test_label_clips_validator_overrides_a_contradicting_vlm_intent(
    server: ScriptedServer,
) -> None:
    turn = make_clip(0, motion=left_turn(), route="GO_LEFT")
    steady = make_clip(1)
    server.scripts = {
        turn.frame_name: [Reply(answer("turning_right"))],
        steady.frame_name: [Reply(status=400, raw=b"no")],
    }
    labels = label_clips([turn, steady], VlmAnnotator(config(server)))
    assert labels[0].actions.lateral == "steer_left"
    assert labels[0].proposed_intent == "turning_right"
    assert labels[0].intent == "turning_left" and labels[0].validator_overrode
    assert labels[0].confidence == 0.5 and labels[0].annotator == "vlm"
    assert labels[1].annotator == "rules" and labels[1].intent == "lane_keeping"
    _, images = user_parts(server.requests[0])
    assert decode_data_url(images[0]).width == 192


def test_build_prompt_mentions_every_taxonomy_group() -> None:
    text = build_prompt(*item(make_clip(0)))
    for heading in ("Longitudinal:", "Lateral:", "Complex:", "Special low speed:"):
        assert heading in text


def test_cli_annotate_with_vlm_across_processes(server: ScriptedServer, tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
    from tests.readback import read_log
    from tests.wod_builders import sequence_frames, write_shards

    sequence = "9" * 32
    convert_wod(
        write_shards(tmp_path / "in", sequence_frames(sequence, 16), shards=2),
        ConvertOptions(out_dir=tmp_path / "logs"),
    )
    env = {k: v for k, v in os.environ.items() if "proxy" not in k.lower()}
    command = [
        sys.executable,
        "-m",
        "silog",
        "annotate",
        str(tmp_path / "logs"),
        "--out",
        str(tmp_path / "vlm"),
        "--annotator",
        "vlm",
        "--vlm-base-url",
        server.url,
        "--vlm-model",
        "test-model",
        "--vlm-cache",
        str(tmp_path / "cache"),
        "--json",
    ]
    first = subprocess.run(command, capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stderr
    assert len(server.requests) == 4  # clips at indices 0, 5, 10, 15
    clips = [
        m for _, m in read_log(tmp_path / "vlm" / log_path(tmp_path, sequence).name)["/label/clip"]
    ]
    assert {c.annotator for c in clips} == {"vlm"} and all(len(c.vqa) == 2 for c in clips)
    assert {c.intent for c in clips} == {"lane_keeping"}
    second = subprocess.run(command, capture_output=True, text=True, env=env)
    assert second.returncode == 0, second.stderr
    assert len(server.requests) == 4  # answered from the cache
