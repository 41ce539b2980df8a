"""The ``vlm`` annotator: one OpenAI-compatible chat-completions call per clip.

The prompt is the paper's Stage-3 intent prompt (appendix "VLM Intent Annotation Prompt"): the
task, three hard constraints, the evidence blocks (kinematic facts, rule pre-classification,
the 20-class taxonomy) and a single-JSON-object answer. The paper decodes the 4-step
chain-of-thought and the auxiliary VQA pairs in the same stage; silog makes exactly one call per
clip, so the same answer also carries ``cot`` and ``vqa``.

The image is the front-3 view: front_left | front | front_right stitched left to right.

Failure policy: timeouts, connection errors, HTTP 429/5xx and answers that do not validate are
retried with exponential backoff; other 4xx are not (the same request fails the same way). A
clip whose tries all fail gets the rules annotator's proposal (``source="rules"``) and its error
is kept in :meth:`VlmAnnotator.stats`: one bad clip never aborts a run.

Clips without kinematics (too little future) or without camera images are still sent; the
prompt says what is missing. Validated answers are cached per frame so a rerun costs nothing.
"""

from __future__ import annotations

import base64
import hashlib
import http.client
import io
import json
import logging
import os
import re
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from PIL import Image

from silog.annotate.cot import ChainOfThought
from silog.annotate.intents import RuleIntent
from silog.annotate.meta_actions import MetaActions
from silog.annotate.proposal import VQA_CATEGORIES, Proposal, VqaPair
from silog.annotate.rules import RulesAnnotator
from silog.logformat.clips import FRONT_CAMERAS, ClipInput
from silog.logformat.taxonomy import INTENT_GROUPS, INTENT_INDEX, INTENTS

log = logging.getLogger(__name__)

CONFIDENCE: dict[str, float] = {"high": 0.9, "medium": 0.6, "low": 0.3}
COT_STEPS = ("perceive", "predict", "judge", "plan")
JPEG_QUALITY = 85
FRAME_HEADER = "X-Silog-Frame"  # lets proxies and test servers tell clips apart
ERROR_CHARS = 300  # an error message kept in stats is cut to this length

INTENT_DESCRIPTIONS: dict[str, str] = {
    "cruising": "steady travel at road speed (about 8 m/s or more) in the current lane",
    "lane_keeping": "staying centred in the lane at a steady, lower (urban) speed",
    "following": "keeping a gap to a lead vehicle and matching its speed",
    "starting": "pulling away from a standstill",
    "stopping": "slowing down to come to a stop within the window",
    "waiting": "stationary, waiting for a light, a queue or right of way",
    "accelerating": "clearly speeding up, no lateral manoeuvre",
    "decelerating": "easing off to a lower speed without stopping",
    "braking": "firm deceleration (about 2.5 m/s^2 or more on average)",
    "lane_change_left": "moving into the adjacent lane on the left",
    "lane_change_right": "moving into the adjacent lane on the right",
    "turning_left": "turning left at an intersection or into a road or driveway",
    "turning_right": "turning right at an intersection or into a road or driveway",
    "u_turn": "reversing the direction of travel (heading change of about 135 deg or more)",
    "yielding": "slowing or holding to give way to a road user with priority",
    "overtaking": "passing a slower or stopped vehicle through the adjacent lane",
    "merging": "joining a traffic flow: on-ramp, ending lane, lanes combining",
    "avoiding_obstacle": "steering around an obstacle (parked car, debris, works) in the lane",
    "parking": "slow manoeuvring into or out of a parking spot",
    "reversing": "driving backwards",
}
assert set(INTENT_DESCRIPTIONS) == set(INTENTS)
assert sorted(i for group in INTENT_GROUPS.values() for i in group) == sorted(INTENTS)

SYSTEM_PROMPT = (
    "You are an expert annotator of autonomous-driving scenes. You answer with exactly one "
    "JSON object and nothing else."
)

HARD_CONSTRAINTS = """\
HARD CONSTRAINTS (violations are rejected):
1. Your intent MUST be logically coherent with the Plan step of your chain-of-thought. If Plan
   says "slow down and yield", do not output accelerating or turning_left.
2. Your intent MUST NOT contradict the kinematic facts. E.g. if lateral_action = steer_left, do
   not output turning_right / lane_change_right; if longitudinal_action = stop, do not output
   cruising.
3. Use the IMAGE only to disambiguate what the kinematics cannot decide, e.g. steer_left at an
   intersection => turning_left; nudge_right around a parked car => avoiding_obstacle, not
   lane_change_right."""

COT_BLOCK = """\
4-STEP CHAIN-OF-THOUGHT (write it yourself, one or two sentences per step):
- Perceive: the scene: road layout, lanes, agents, signals, obstacles.
- Predict: how the scene and its agents evolve over the next few seconds.
- Judge: risks, and what the kinematics together with the scene imply.
- Plan: the ego's manoeuvre for the next 3 s."""

ANSWER_FORMAT = """\
Respond with a single JSON object:
{"intent": "<one of the taxonomy keys>",
 "confidence": "<high|medium|low>",
 "rationale": "<one sentence citing your Plan step and the image>",
 "coherent_with_cot": true,
 "cot": {"perceive": "...", "predict": "...", "judge": "...", "plan": "..."},
 "vqa": [{"category": "<VQA_CATEGORY>", "question": "...", "answer": "..."}]}
""".replace("VQA_CATEGORY", "|".join(VQA_CATEGORIES))


class VlmError(ValueError):
    """A configuration problem: missing base URL or model, a bad setting."""


class InvalidAnswer(ValueError):
    """The server answered, but not with a usable label; worth asking again."""


class HttpStatusError(Exception):
    """A non-2xx reply; ``retryable`` for 429 and 5xx."""

    def __init__(self, status: int, detail: str) -> None:
        self.status = status
        self.retryable = status == 429 or status >= 500
        super().__init__(f"HTTP {status}: {detail}" if detail else f"HTTP {status}")


class VlmFailure(Exception):
    """Every try for a clip failed."""


# Failures a repeated request may not see again. OSError covers timeouts (TimeoutError), refused
# or reset connections and urllib's URLError; HTTPException covers truncated or garbled replies.
TRANSIENT = (OSError, http.client.HTTPException, InvalidAnswer)


@dataclass(frozen=True)
class VlmConfig:
    """Where and how to ask. ``retries`` counts the tries after the first one."""

    base_url: str
    model: str
    api_key: str = field(default="", repr=False)  # never printed, logged or cached
    timeout_s: float = 60.0  # per socket operation (connect, each read), as urllib applies it
    retries: int = 3
    concurrency: int = 4
    cache_dir: Path | None = None
    max_image_width: int = 1536
    temperature: float = 0.0
    backoff_s: float = 0.2  # wait before retry k (1-based) is backoff_s * 2 ** (k - 1)
    json_mode: bool = True  # send response_format json_object; off for servers that reject it

    def __post_init__(self) -> None:
        if not self.base_url:
            raise VlmError("VLM base URL missing: set SILOG_VLM_BASE_URL (or OPENAI_BASE_URL)")
        if not self.base_url.startswith(("http://", "https://")):
            raise VlmError(f"VLM base URL must start with http:// or https://: {self.base_url!r}")
        if not self.model:
            raise VlmError("VLM model missing: set SILOG_VLM_MODEL")
        if self.timeout_s <= 0 or self.retries < 0 or self.concurrency < 1:
            raise VlmError("timeout_s must be > 0, retries >= 0 and concurrency >= 1")
        if self.max_image_width < 1 or self.backoff_s < 0:
            raise VlmError("max_image_width must be >= 1 and backoff_s >= 0")
        object.__setattr__(self, "base_url", self.base_url.rstrip("/"))
        if self.cache_dir is not None:
            object.__setattr__(self, "cache_dir", Path(self.cache_dir))

    @classmethod
    def from_env(cls, **overrides: Any) -> VlmConfig:
        """Base URL, model and key from the environment; keyword overrides win over it."""
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise VlmError(f"unknown VLM settings: {', '.join(sorted(unknown))}")
        env = os.environ
        settings: dict[str, Any] = {
            "base_url": env.get("SILOG_VLM_BASE_URL") or env.get("OPENAI_BASE_URL") or "",
            "model": env.get("SILOG_VLM_MODEL") or "",
            "api_key": env.get("SILOG_VLM_API_KEY") or env.get("OPENAI_API_KEY") or "",
        }
        settings.update(overrides)
        return cls(**settings)


# --- prompt -------------------------------------------------------------------------------


def build_prompt(clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None) -> str:
    """The user-turn text: task, constraints, evidence blocks, taxonomy and answer format."""
    has_image = any(clip.front_images.get(slug) for slug in FRONT_CAMERAS)
    blocks = [
        _task_block(has_image),
        HARD_CONSTRAINTS,
        COT_BLOCK,
        _facts_block(clip, actions),
        _rule_block(rule),
        _taxonomy_block(),
        ANSWER_FORMAT + _vqa_instruction(has_image),
    ]
    return "\n\n".join(blocks)


def _task_block(has_image: bool) -> str:
    view = (
        "the stitched front-3 camera view (front_left | front | front_right, left to right) "
        "at the clip's current instant"
        if has_image
        else "NO camera image (none was recorded for this clip)"
    )
    return (
        "TASK: Driving intent classification (20-class taxonomy).\n\n"
        f"You are given {view}, plus kinematic ground truth of the ego vehicle's next 3 s "
        "measured from its logged trajectory. Reason in a 4-step chain-of-thought, then assign "
        "exactly ONE intent label from the taxonomy below."
    )


def _facts_block(clip: ClipInput, actions: MetaActions | None) -> str:
    head = "KINEMATIC FACTS (ego vehicle, next 3 s; lateral and heading: left positive):"
    if actions is None:
        return (
            f"{head}\n- unavailable: the clip has too little logged future; decide from the "
            f"image and the route command.\n- route_command: {clip.route_command}"
        )
    f = actions.facts
    return "\n".join(
        [
            head,
            f"- longitudinal_action: {actions.longitudinal}",
            f"- lateral_action: {actions.lateral}",
            f"- start_speed: {f.start_speed:.1f} m/s",
            f"- end_speed: {f.end_speed:.1f} m/s",
            f"- max_speed: {f.max_speed:.1f} m/s",
            f"- heading_change: {f.heading_change_deg:+.1f} deg",
            f"- total_distance: {f.distance:.1f} m",
            f"- forward_displacement: {f.forward_displacement:+.1f} m",
            f"- lateral_displacement: {f.lateral_displacement:+.1f} m",
            f"- sustained_yaw: {f.sustained_yaw or 'none'}",
            f"- route_command: {clip.route_command}",
        ]
    )


def _rule_block(rule: RuleIntent | None) -> str:
    if rule is None:
        return "RULE PRE-CLASSIFICATION:\n- unavailable (no kinematic facts)"
    return (
        "RULE PRE-CLASSIFICATION:\n"
        f"- candidate_intent: {rule.intent}\n"
        f"- reason: {rule.reason}\n"
        f"- needs_llm: {'true' if rule.needs_llm else 'false'}"
    )


def _taxonomy_block() -> str:
    lines = ["INTENT TAXONOMY (key: description):"]
    for group, intents in INTENT_GROUPS.items():
        lines.append(f"{group.replace('_', ' ').capitalize()}:")
        lines.extend(f"- {intent}: {INTENT_DESCRIPTIONS[intent]}" for intent in intents)
    return "\n".join(lines)


def _vqa_instruction(has_image: bool) -> str:
    if not has_image:
        return 'There is no image, so return "vqa": [].'
    return (
        '"vqa" holds 3 to 6 question/answer pairs about what the image shows, each with one of '
        f"the categories {', '.join(VQA_CATEGORIES)}; answer only from what is visible."
    )


# --- image --------------------------------------------------------------------------------


def stitch_front3(front_images: Mapping[str, bytes], max_width: int = 1536) -> bytes:
    """front_left | front | front_right as one JPEG at the smallest common height, scaled down
    to at most ``max_width``. Missing cameras are skipped; none at all gives ``b""``.

    Raises ValueError for a camera whose bytes are not a decodable image.
    """
    opened = [
        (slug, _open_image(slug, front_images[slug]))
        for slug in FRONT_CAMERAS
        if front_images.get(slug)
    ]
    if not opened:
        return b""
    height = min(image.height for _, image in opened)
    widths = [image.width * height / image.height for _, image in opened]
    total = sum(widths)
    target = min(max(1, round(total)), max_width)
    scale = target / total
    out_height = max(1, round(height * scale))
    # Cumulative rounding: the slices add up to exactly ``target`` pixels.
    cumulative, edges = 0.0, [0]
    for width in widths:
        cumulative += width
        edges.append(round(cumulative * scale))
    canvas = Image.new("RGB", (target, out_height))
    for (slug, image), left, right in zip(opened, edges, edges[1:], strict=False):
        canvas.paste(_fit(slug, image, (max(1, right - left), out_height)), (left, 0))
    buffer = io.BytesIO()
    canvas.save(buffer, "JPEG", quality=JPEG_QUALITY)
    return buffer.getvalue()


def _open_image(slug: str, data: bytes) -> Image.Image:
    try:
        return Image.open(io.BytesIO(data))
    except OSError as exc:  # PIL.UnidentifiedImageError is an OSError
        raise ValueError(f"camera {slug}: not a decodable image ({exc})") from None


def _fit(slug: str, image: Image.Image, size: tuple[int, int]) -> Image.Image:
    # draft() lets the JPEG decoder skip detail it would throw away (1/2, 1/4, 1/8 scale):
    # full-size WOD frames are several times wider than the stitched view needs.
    try:
        image.draft("RGB", size)
        rgb = image.convert("RGB")
    except OSError as exc:  # truncated or corrupt data only shows up on decode
        raise ValueError(f"camera {slug}: not a decodable image ({exc})") from None
    return rgb if rgb.size == size else rgb.resize(size, Image.Resampling.LANCZOS)


# --- answers ------------------------------------------------------------------------------


@dataclass(frozen=True)
class VlmAnswer:
    """A validated answer; what the cache holds."""

    intent: str
    confidence: str  # high | medium | low
    cot: ChainOfThought
    vqa: tuple[VqaPair, ...]
    rationale: str = ""
    coherent_with_cot: bool = True

    def proposal(self) -> Proposal:
        level = self.confidence if self.coherent_with_cot else "low"  # the model doubts itself
        return Proposal(self.intent, CONFIDENCE[level], self.cot, self.vqa)

    def to_json(self) -> dict[str, Any]:
        return {
            "intent": self.intent,
            "confidence": self.confidence,
            "rationale": self.rationale,
            "coherent_with_cot": self.coherent_with_cot,
            "cot": {step: getattr(self.cot, step) for step in COT_STEPS},
            "vqa": [
                {"category": p.category, "question": p.question, "answer": p.answer}
                for p in self.vqa
            ],
        }


FENCE = re.compile(r"^\s*```[A-Za-z]*\s*\n?(.*?)\n?\s*```\s*$", re.DOTALL)


def parse_answer(text: str) -> VlmAnswer:
    """Parse and validate the model's JSON (```json fences tolerated). Bad VQA entries are
    dropped; anything else wrong raises :class:`InvalidAnswer`."""
    fenced = FENCE.match(text)
    body = fenced.group(1) if fenced else text
    try:
        record = json.loads(body)
    except json.JSONDecodeError:
        record = _embedded_object(body)
    return validate_answer(record)


def _embedded_object(text: str) -> Any:
    # Some models wrap the object in a sentence; take the outermost braces before giving up.
    start, end = text.find("{"), text.rfind("}")
    if start < 0 or end <= start:
        raise InvalidAnswer(f"answer is not JSON: {text[:80]!r}")
    try:
        return json.loads(text[start : end + 1])
    except json.JSONDecodeError as exc:
        raise InvalidAnswer(f"answer is not JSON: {exc.msg}") from None


def validate_answer(record: Any) -> VlmAnswer:
    if not isinstance(record, dict):
        raise InvalidAnswer("answer is not a JSON object")
    intent = record.get("intent")
    if not isinstance(intent, str) or intent.strip() not in INTENT_INDEX:
        raise InvalidAnswer(f"unknown intent {intent!r}")
    confidence = record.get("confidence")
    level = confidence.strip().lower() if isinstance(confidence, str) else None
    if level not in CONFIDENCE:
        raise InvalidAnswer(f"confidence must be high, medium or low, got {confidence!r}")
    cot = record.get("cot")
    if not isinstance(cot, dict) or not all(
        isinstance(cot.get(step), str) and cot[step].strip() for step in COT_STEPS
    ):
        raise InvalidAnswer("'cot' needs non-empty string perceive, predict, judge and plan")
    rationale = record.get("rationale")
    return VlmAnswer(
        intent=intent.strip(),
        confidence=level,
        cot=ChainOfThought(*(cot[step].strip() for step in COT_STEPS)),
        vqa=_valid_vqa(record.get("vqa")),
        rationale=rationale.strip() if isinstance(rationale, str) else "",
        coherent_with_cot=record.get("coherent_with_cot") is not False,
    )


def _valid_vqa(entries: Any) -> tuple[VqaPair, ...]:
    # VQA is auxiliary: a bad pair costs that pair, not the clip's intent.
    if not isinstance(entries, list):
        return ()
    pairs = []
    for entry in entries:
        if not isinstance(entry, dict):
            continue
        category, question, answer = (entry.get(k) for k in ("category", "question", "answer"))
        if (
            category in VQA_CATEGORIES
            and isinstance(question, str)
            and question.strip()
            and isinstance(answer, str)
            and answer.strip()
        ):
            pairs.append(VqaPair(category, question.strip(), answer.strip()))
    return tuple(pairs)


def message_content(body: bytes) -> str:
    """``choices[0].message.content`` of a chat-completions reply."""
    try:
        reply = json.loads(body)
        content = reply["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError):
        raise InvalidAnswer("reply has no choices[0].message.content") from None
    if isinstance(content, list):  # some servers return content parts even for text
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if not isinstance(content, str) or not content.strip():
        raise InvalidAnswer("reply content is empty")
    return content


# --- annotator ----------------------------------------------------------------------------


class VlmAnnotator:
    """Intent, CoT and VQA from a VLM; rules when the VLM cannot answer. Thread-safe."""

    name = "vlm"
    version = "1"
    needs_images = True

    def __init__(self, config: VlmConfig) -> None:
        self.config = config
        self._url = f"{config.base_url}/chat/completions"
        self._opener = urllib.request.build_opener()  # honours the usual *_proxy variables
        self._fallback = RulesAnnotator()
        self._lock = threading.Lock()
        self._counts = {"requests": 0, "cache_hits": 0, "retries": 0, "failures": 0}
        self._errors: list[tuple[str, str]] = []

    def __getstate__(self) -> VlmConfig:
        # Sent to worker processes as its settings; each process counts for itself.
        return self.config

    def __setstate__(self, config: VlmConfig) -> None:
        self.__init__(config)  # type: ignore[misc]

    def stats(self) -> dict[str, Any]:
        """Counters since construction and the ``(frame_name, error)`` of each fallback."""
        with self._lock:
            return {**self._counts, "errors": list(self._errors)}

    def annotate_batch(
        self, items: list[tuple[ClipInput, MetaActions | None, RuleIntent | None]]
    ) -> list[Proposal]:
        if len(items) <= 1:
            return [self.annotate(*item) for item in items]
        with ThreadPoolExecutor(max_workers=self.config.concurrency) as pool:
            return list(pool.map(lambda item: self.annotate(*item), items))

    def annotate(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal:
        try:
            return self._ask(clip, actions, rule)
        except Exception as exc:  # a failed clip must never abort the run: fall back
            error = _describe(exc)
            with self._lock:
                self._counts["failures"] += 1
                self._errors.append((clip.frame_name, error))
            log.warning("vlm: %s falls back to rules: %s", clip.frame_name, error)
            return replace(self._fallback.annotate(clip, actions, rule), source="rules")

    def _ask(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal:
        prompt = build_prompt(clip, actions, rule)
        image = stitch_front3(clip.front_images, self.config.max_image_width)
        cache_path = self._cache_path(clip.frame_name, prompt, image)
        cached = _read_cache(cache_path) if cache_path is not None else None
        if cached is not None:
            self._count("cache_hits")
            return cached.proposal()
        answer = self._complete(clip.frame_name, self._payload(prompt, image))
        if cache_path is not None:
            _write_cache(cache_path, answer)
        return answer.proposal()

    def _payload(self, prompt: str, image: bytes) -> bytes:
        parts: list[dict[str, Any]] = [{"type": "text", "text": prompt}]
        if image:
            url = "data:image/jpeg;base64," + base64.b64encode(image).decode("ascii")
            parts.append({"type": "image_url", "image_url": {"url": url}})
        payload: dict[str, Any] = {
            "model": self.config.model,
            "temperature": self.config.temperature,
            "messages": [
                {"role": "system", "content": SYSTEM_PROMPT},
                {"role": "user", "content": parts},
            ],
        }
        if self.config.json_mode:
            payload["response_format"] = {"type": "json_object"}
        return json.dumps(payload).encode("utf-8")

    def _complete(self, frame_name: str, body: bytes) -> VlmAnswer:
        """POST until an answer validates, the error is permanent, or the tries run out."""
        last: BaseException | None = None
        for attempt in range(self.config.retries + 1):
            if attempt:
                self._count("retries")
                time.sleep(self.config.backoff_s * 2 ** (attempt - 1))
            self._count("requests")
            try:
                return parse_answer(message_content(self._post(frame_name, body)))
            except HttpStatusError as exc:
                if not exc.retryable:
                    raise
                last = exc
            except TRANSIENT as exc:
                last = exc
        raise VlmFailure(f"{self.config.retries + 1} tries failed, last: {_describe(last)}")

    def _post(self, frame_name: str, body: bytes) -> bytes:
        headers = {"Content-Type": "application/json", FRAME_HEADER: frame_name}
        if self.config.api_key:
            headers["Authorization"] = f"Bearer {self.config.api_key}"
        request = urllib.request.Request(self._url, data=body, headers=headers, method="POST")
        try:
            with self._opener.open(request, timeout=self.config.timeout_s) as response:
                return response.read()
        except urllib.error.HTTPError as exc:
            raise HttpStatusError(exc.code, _error_detail(exc)) from None

    def _cache_path(self, frame_name: str, prompt: str, image: bytes) -> Path | None:
        if self.config.cache_dir is None:
            return None
        digest = hashlib.sha256()
        for part in (self.config.model.encode(), SYSTEM_PROMPT.encode(), prompt.encode(), image):
            digest.update(len(part).to_bytes(8, "little"))  # length-prefixed: no ambiguity
            digest.update(part)
        safe_name = re.sub(r"[^A-Za-z0-9._-]", "_", frame_name)
        return self.config.cache_dir / f"{safe_name}.{digest.hexdigest()[:16]}.json"

    def _count(self, key: str) -> None:
        with self._lock:
            self._counts[key] += 1


def _read_cache(path: Path) -> VlmAnswer | None:
    """The cached answer, or None when absent or unreadable (it is then asked for again)."""
    try:
        return validate_answer(json.loads(path.read_text(encoding="utf-8")))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:  # InvalidAnswer and JSONDecodeError are ValueErrors
        log.warning("vlm: ignoring unreadable cache file %s: %s", path, exc)
        return None


def _write_cache(path: Path, answer: VlmAnswer) -> None:
    # Temp file + os.replace: a killed run never leaves a half-written entry behind.
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as handle:
                json.dump(answer.to_json(), handle, ensure_ascii=False, indent=1)
            os.replace(temp, path)
        except BaseException:
            Path(temp).unlink(missing_ok=True)
            raise
    except OSError as exc:  # the answer is good; losing its cache entry only costs a rerun
        log.warning("vlm: cannot write cache file %s: %s", path, exc)


def _error_detail(exc: urllib.error.HTTPError) -> str:
    try:
        text = exc.read().decode("utf-8", "replace")
    except (OSError, http.client.HTTPException):
        text = ""
    finally:
        exc.close()
    return " ".join(text.split())[:200]


def _describe(exc: BaseException | None) -> str:
    if exc is None:
        return "no tries"
    if isinstance(exc, VlmFailure | HttpStatusError | ValueError):
        text = str(exc)
    else:
        text = f"{type(exc).__name__}: {exc}"
    return text[:ERROR_CHARS]
