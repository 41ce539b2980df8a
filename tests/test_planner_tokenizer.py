import math
import random
import re

import numpy as np
import pytest

from silog.annotate.cot import ChainOfThought
from silog.annotate.intents import rule_intent
from silog.annotate.meta_actions import label_meta_actions
from silog.annotate.rules import RulesAnnotator
from silog.logformat.clips import ClipInput
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS
from silog.logformat.trajectory import TrajectoryStates
from silog.planner.bridge import DEFAULT_INTENT, IntentParse, ParseStats, parse_intent
from silog.planner.tokenizer import (
    SPECIAL_TOKENS,
    TokenizerError,
    WordTokenizer,
    canonical_text,
)
from silog.synth.annotations import chain_of_thought, cot_text, vqa
from silog.synth.facts import SceneFacts, Thing


# ------------------------------------------------------------------------------- corpus
def _rules_cot(route: str, speed: float, yaw_step_deg: float, accel: float) -> str:
    """The rules annotator's cot_text for a clip with these kinematics."""
    past_x, past_y = (np.arange(16) - 15) * 0.25 * speed, np.zeros(16)
    xs, ys, yaw, x, y, v = [], [], 0.0, 0.0, 0.0, speed
    for _ in range(20):
        v = max(v + accel * 0.25, 0.0)
        yaw += math.radians(yaw_step_deg)
        x, y = x + 0.25 * v * math.cos(yaw), y + 0.25 * v * math.sin(yaw)
        xs.append(x)
        ys.append(y)
    actions = label_meta_actions(past_x, past_y, np.array(xs), np.array(ys))
    rule = rule_intent(actions, route)
    clip = ClipInput("seq", "seq-0", 0, 0, None, route, TrajectoryStates(), TrajectoryStates())
    proposal = RulesAnnotator().annotate(clip, actions, rule)
    assert proposal.intent is not None
    return proposal.cot.text(proposal.intent)


RULES_COTS = [
    _rules_cot("GO_STRAIGHT", 12.0, 0.0, 0.0),
    _rules_cot("GO_LEFT", 6.0, 4.5, 0.0),
    _rules_cot("GO_RIGHT", 6.0, -4.5, -0.5),
    _rules_cot("UNKNOWN", 10.0, 0.0, -3.5),
    _rules_cot("GO_STRAIGHT", 3.0, 0.0, 1.5),
    _rules_cot("GO_STRAIGHT", 8.0, 0.6, 0.0),
]

LEAD = Thing("suv", 30.0, 0.2, 0.0, 6.5, 4.8, 1.9, 1.7)
ONCOMING = Thing("car", 45.0, 5.0, math.pi, 11.0, 4.5, 1.8, 1.5)
WALKER = Thing("pedestrian", 18.0, 1.0, math.pi / 2, 1.2, 0.5, 0.5, 1.7)


def _scene(**overrides: object) -> SceneFacts:
    values: dict[str, object] = {
        "ego_speed": 9.3,
        "ego_accel": -0.6,
        "lanes_per_direction": 2,
        "light": {"state": "red", "distance_m": 24.0, "changes_in_s": 2.5},
        "intersection_m": 30.0,
        "crosswalk_m": 20.0,
        "lead": LEAD,
        "vehicles": (LEAD, ONCOMING),
        "parked": (),
        "pedestrians": (WALKER,),
        "crossing": (WALKER,),
        "obstacle": None,
        "cones": 0,
        "special": None,
        "signs": ("SPEED LIMIT 30",),
        "route": "GO_STRAIGHT",
        "occlusion": {"lead": 0.3},
    }
    values.update(overrides)
    return SceneFacts(**values)  # type: ignore[arg-type]


SCENES = [
    (_scene(), "stopping"),
    (_scene(light=None, crossing=(), signs=()), "following"),
    (_scene(lead=None, vehicles=(ONCOMING,), light=None, crossing=()), "u_turn"),
    (_scene(ego_speed=0.0, ego_accel=0.0), "waiting"),
]
SYNTH_COTS = [
    cot_text(chain_of_thought(facts, intent, "a two-lane urban street"), intent)
    for facts, intent in SCENES
]
rng = np.random.default_rng(0)
VQA_TEXTS = [
    text
    for facts, intent in SCENES
    for pair in vqa(facts, intent, rng)
    for text in (pair["question"], pair["answer"])
]
CORPUS = RULES_COTS + SYNTH_COTS + VQA_TEXTS


def _normalised(text: str) -> str:
    """The canonical form written independently: collapse whitespace, lower-case, then restore
    the header and tag spellings."""
    out = " ".join(text.split()).lower()
    for step in ("Perceive", "Predict", "Judge", "Plan"):
        out = re.sub(rf"(?<![\w]){step.lower()}:", f"{step}:", out)
    return out.replace("<intent>", "<INTENT>").replace("</intent>", "</INTENT>")


@pytest.fixture(scope="module")
def tok() -> WordTokenizer:
    return WordTokenizer.train(CORPUS, min_freq=1)


def _markers(tok: WordTokenizer, ids: list[int]) -> int:
    return sum(i in (tok.token_id("<sp>"), tok.token_id("<nosp>")) for i in ids)


# ------------------------------------------------------------------------------- vocabulary
def test_vocabulary_is_deterministic_and_independent_of_corpus_order() -> None:
    first = WordTokenizer.train(CORPUS)
    shuffled = list(CORPUS)
    random.Random(7).shuffle(shuffled)
    assert WordTokenizer.train(shuffled).vocab == first.vocab
    assert WordTokenizer.train(iter(CORPUS)).vocab == first.vocab


def test_corpus_words_by_descending_frequency_ties_alphabetical() -> None:
    texts = ["b a c", "a b", "a z", "y"]
    tok = WordTokenizer.train(texts, min_freq=1)
    assert tok.vocab[len(SPECIAL_TOKENS) :] == ("a", "b", "c", "y", "z")
    assert WordTokenizer.train(texts).vocab[len(SPECIAL_TOKENS) :] == ("a", "b")  # min_freq 2


def test_max_size_caps_the_whole_vocabulary() -> None:
    tok = WordTokenizer.train(CORPUS, min_freq=1, max_size=len(SPECIAL_TOKENS) + 5)
    assert tok.vocab_size == len(SPECIAL_TOKENS) + 5
    assert (
        tok.vocab[len(SPECIAL_TOKENS) :]
        == WordTokenizer.train(CORPUS, min_freq=1).vocab[
            len(SPECIAL_TOKENS) : len(SPECIAL_TOKENS) + 5
        ]
    )
    with pytest.raises(TokenizerError, match="max_size"):
        WordTokenizer.train(CORPUS, max_size=10)
    with pytest.raises(TokenizerError, match="min_freq"):
        WordTokenizer.train(CORPUS, min_freq=0)


def test_special_ids_are_fixed(tok: WordTokenizer) -> None:
    empty = WordTokenizer.train([])
    assert empty.vocab == SPECIAL_TOKENS
    for t in (tok, empty):
        assert (t.pad_id, t.unk_id, t.bos_id, t.eos_id) == (0, 1, 2, 3)
        assert t.step_token_ids == (4, 5, 6, 7)
        assert (t.intent_open_id, t.intent_close_id) == (8, 9)
        assert t.intent_token_ids == tuple(range(10, 30))
        assert [t.route_token_id(r) for r in ("UNKNOWN", "GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")] == [
            30,
            31,
            32,
            33,
        ]
        assert (t.question_id, t.answer_id) == (34, 35)
    assert tok.route_token_id("go_left") == tok.token_id("route_go_left")
    with pytest.raises(TokenizerError, match="unknown route"):
        tok.route_token_id("GO_BACK")


def test_each_intent_name_is_one_token_in_spans_and_free_text(tok: WordTokenizer) -> None:
    for k, name in enumerate(INTENTS):
        assert tok.encode(name) == [tok.intent_token_ids[k]]
        assert tok.encode(name.upper()) == [tok.intent_token_ids[k]]
        assert tok.encode(f"<INTENT>{name}</INTENT>") == [
            tok.intent_open_id,
            tok.intent_token_ids[k],
            tok.intent_close_id,
        ]
        sentence = tok.encode(f"the ego is {name} now")
        assert tok.intent_token_ids[k] in sentence and len(sentence) == 5
    # Space inside the tags is dropped, so the span stays three tokens.
    assert tok.encode("<intent>  braking </Intent>") == tok.encode("<INTENT>braking</INTENT>")


def test_step_headers_and_tags_map_to_their_tokens(tok: WordTokenizer) -> None:
    ids = tok.encode("Perceive: a Predict: b Judge: c Plan: d")
    assert [ids[i] for i in (0, 2, 4, 6)] == list(tok.step_token_ids)
    # Only the title-case header is a step tag: "plan:" in prose stays a word and a colon.
    assert tok.step_token_ids[3] not in tok.encode("the plan: slow down")
    assert tok.step_token_ids[3] not in tok.encode("Replan: x")


def test_other_snake_case_words_are_split_on_the_underscore(tok: WordTokenizer) -> None:
    ids = tok.encode("go_straight")
    assert ids == [tok.token_id("go"), tok.token_id("_"), tok.token_id("straight")]
    assert tok.decode(ids) == "go_straight"
    assert tok.encode("route_go_right") == [tok.route_token_id("GO_RIGHT")]


def test_numbers_are_digit_tokens(tok: WordTokenizer) -> None:
    ids = tok.encode("12.5")
    assert [tok.vocab[i] for i in ids] == ["1", "2", ".", "5"]
    assert tok.decode(ids) == "12.5"
    # Digits are fixed tokens: any number encodes even with an empty corpus.
    empty = WordTokenizer.train([])
    assert empty.unk_id not in empty.encode("907.31")
    assert empty.decode(empty.encode("907.31")) == "907.31"
    for text in ("-12 deg", "+0 deg", "5-10 m", "2.5 m/s^2", "15%", "(2.5 s)", "12 13"):
        assert tok.decode(tok.encode(text)) == text


def test_unknown_words_become_unk(tok: WordTokenizer) -> None:
    ids = tok.encode("the zeppelin moves")
    assert ids[1] == tok.unk_id
    assert tok.unk_id not in (ids[0], ids[2])
    assert tok.decode(ids) == "the <unk> moves"
    assert tok.decode(tok.encode("the zeppelin's")) == "the <unk>'s"


# ------------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("text", CORPUS)
def test_round_trip_of_corpus_texts(tok: WordTokenizer, text: str) -> None:
    ids = tok.encode(text)
    assert tok.unk_id not in ids
    assert canonical_text(text) == _normalised(text)
    assert tok.decode(ids) == canonical_text(text)
    assert tok.decode([tok.bos_id, *ids, tok.eos_id, tok.pad_id, tok.pad_id]) == tok.decode(ids)


@pytest.mark.parametrize("text", RULES_COTS + SYNTH_COTS)
def test_template_cot_needs_no_spacing_markers(tok: WordTokenizer, text: str) -> None:
    assert _markers(tok, tok.encode(text)) == 0


def test_cot_text_round_trip_keeps_headers_and_intent_span(tok: WordTokenizer) -> None:
    cot = ChainOfThought(
        "Ego moves at 12.5 m/s; the route command is GO_LEFT.",
        "Over the next 3 s the ego reaches 6.0 m/s, heading change +41 deg.",
        "Kinematics say decelerate and steer_left: steer_left, heading 41 deg, GO_LEFT.",
        "Slow for the turn and turn left as the route asks.",
    )
    text = cot.text("turning_left")
    decoded = tok.decode(tok.encode(text))
    assert decoded == (
        "Perceive: ego moves at 12.5 m/s; the route command is go_left. "
        "Predict: over the next 3 s the ego reaches 6.0 m/s, heading change +41 deg. "
        "Judge: kinematics say decelerate and steer_left: steer_left, heading 41 deg, go_left. "
        "Plan: slow for the turn and turn left as the route asks. <INTENT>turning_left</INTENT>"
    )
    assert parse_intent(decoded) == IntentParse(
        INTENT_INDEX["turning_left"], "turning_left", True, ""
    )


@pytest.mark.parametrize(
    ("text", "canonical"),
    [
        ("  Yes  -  2\tcars,\n one 'parked' ", "yes - 2 cars, one 'parked'"),
        ('a "Stop" sign', 'a "stop" sign'),
        ("x ,y (z ) a- b 3 .5", "x ,y (z ) a- b 3 .5"),
        ("Plan:go <Intent> Braking </INTENT>.", "Plan:go <INTENT>braking</INTENT>."),
        ("Déjà VU — ok…", "déjà vu — ok…"),
    ],
)
def test_canonical_form_only_normalises_case_and_whitespace(text: str, canonical: str) -> None:
    assert canonical_text(text) == canonical
    assert canonical_text(canonical) == canonical
    tok = WordTokenizer.train([text], min_freq=1)
    assert tok.decode(tok.encode(text)) == canonical


def test_round_trip_is_exact_on_random_texts() -> None:
    pieces = [
        "a", "ego", "s", "t", "'", '"', "-", "+", ".", ",", ":", "(", ")", "/", "_", "^", "%",
        "1", "2", "0", "Plan:", "Judge:", "<INTENT>", "</intent>", "braking", "é", "—", "<", ">",
    ]  # fmt: skip
    gaps = ["", "", " ", "  ", "\n"]
    chooser = random.Random(3)
    for _ in range(400):
        text = "".join(
            chooser.choice(gaps) + chooser.choice(pieces) for _ in range(chooser.randint(0, 14))
        )
        canonical = canonical_text(text)
        assert canonical_text(canonical) == canonical
        tok = WordTokenizer.train([text], min_freq=1)
        assert tok.decode(tok.encode(text)) == canonical, repr(text)


def test_decode_survives_stray_markers_and_rejects_bad_ids(tok: WordTokenizer) -> None:
    sp, nosp = tok.token_id("<sp>"), tok.token_id("<nosp>")
    a, b = tok.token_id("the"), tok.token_id("ego")
    assert tok.decode([sp, a, nosp, sp, b, nosp]) == "the ego"
    assert tok.decode([a, nosp, b]) == "theego"
    assert tok.decode([]) == ""
    with pytest.raises(TokenizerError, match="outside"):
        tok.decode([tok.vocab_size])
    with pytest.raises(TokenizerError, match="outside"):
        tok.decode([-1])
    with pytest.raises(TokenizerError, match="not an integer"):
        tok.decode([1.5])  # type: ignore[list-item]


# ------------------------------------------------------------------------------- persistence
def test_json_round_trip(tok: WordTokenizer) -> None:
    payload = tok.to_json()
    again = WordTokenizer.from_json(payload)
    assert again == tok
    assert again.encode(CORPUS[0]) == tok.encode(CORPUS[0])


@pytest.mark.parametrize(
    "corrupt",
    [
        lambda p: [p],
        lambda p: {**p, "format": "something.else"},
        lambda p: {**p, "version": 99},
        lambda p: {k: v for k, v in p.items() if k != "vocab"},
        lambda p: {**p, "vocab": "abc"},
        lambda p: {**p, "vocab": [*p["vocab"], p["vocab"][-1]]},  # duplicate
        lambda p: {**p, "vocab": [*p["vocab"], 7]},
        lambda p: {**p, "vocab": [*p["vocab"], "two words"]},
        lambda p: {**p, "vocab": [*p["vocab"], "Upper"]},
        lambda p: {**p, "vocab": p["vocab"][1:]},  # special layout shifted
        lambda p: {**p, "vocab": [p["vocab"][0], p["vocab"][2], p["vocab"][1], *p["vocab"][3:]]},
    ],
)
def test_corrupt_payload_raises(tok: WordTokenizer, corrupt) -> None:
    with pytest.raises(TokenizerError):
        WordTokenizer.from_json(corrupt(tok.to_json()))


# ------------------------------------------------------------------------------- bridge
@pytest.mark.parametrize("name", INTENTS)
def test_bridge_parses_every_intent(name: str) -> None:
    for text in (
        f"Plan: go. <INTENT>{name}</INTENT>",
        f"<intent>{name.upper()}</intent>",
        f"<Intent>  {name}\n</INTENT> trailing",
    ):
        assert parse_intent(text) == IntentParse(INTENT_INDEX[name], name, True, "")


def test_bridge_last_span_wins() -> None:
    text = "<INTENT>braking</INTENT> on second thought <INTENT>yielding</INTENT>"
    assert parse_intent(text).name == "yielding"
    assert parse_intent("<INTENT>a <INTENT>merging</INTENT>").name == "merging"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("Plan: keep going.", "no intent span"),
        ("", "no intent span"),
        ("Plan: turn. <INTENT>turning_le", "unterminated intent span"),
        ("<INTENT></INTENT>", "empty intent span"),
        ("<INTENT>  </INTENT>", "empty intent span"),
        ("<INTENT>flying</INTENT>", "unknown intent 'flying'"),
        ("<INTENT>LANE KEEPING</INTENT>", "malformed intent 'LANE KEEPING'"),
        ("<INTENT>u_turn2</INTENT>", "malformed intent 'u_turn2'"),
        ("<INTENT>stopping</INTENT> <INTENT>hovering</INTENT>", "unknown intent 'hovering'"),
    ],
)
def test_bridge_falls_back_with_a_reason(text: str, reason: str) -> None:
    parse = parse_intent(text)
    assert parse == IntentParse(INTENT_INDEX[DEFAULT_INTENT], DEFAULT_INTENT, False, reason)


def test_bridge_reads_decoded_token_ids(tok: WordTokenizer) -> None:
    for k, name in enumerate(INTENTS):
        ids = [tok.bos_id, *tok.encode("Plan: go."), tok.intent_open_id, tok.intent_token_ids[k]]
        ids += [tok.intent_close_id, tok.eos_id]
        assert parse_intent(tok.decode(ids)).index == k == INTENT_INDEX[name]
    assert not parse_intent(tok.decode([tok.bos_id, tok.unk_id, tok.eos_id])).ok


def test_parse_stats_rate() -> None:
    stats = ParseStats()
    assert stats.rate == 0.0
    for text in (
        "<INTENT>braking</INTENT>",
        "nothing",
        "<INTENT>x</INTENT>",
        "<INTENT>u_turn</INTENT>",
    ):
        stats.add(parse_intent(text))
    assert (stats.total, stats.failures) == (4, 2)
    assert stats.rate == 0.5
