"""Word-level tokenizer whose vocabulary is read off the training CoT and VQA text.

Text is lower-cased and split into words, single digits and single punctuation characters
("12.5" is "1" "2" "." "5", so numbers need no vocabulary of their own). The step headers
("Perceive:" ...), the intent tags, the 20 intent names and the route words are atomic tokens,
so a well-formed intent span is exactly three tokens.

Canonical form (:func:`canonical_text`): whitespace runs collapse to one space and the ends are
stripped; everything is lower-cased except the step headers, which are only recognised in their
title-case spelling and are kept as written, and the intent tags, written ``<INTENT>`` and
``</INTENT>`` whatever their case in the input, with no space just inside them.
``decode(encode(x)) == canonical_text(x)`` for every text whose pieces are all in the
vocabulary; out-of-vocabulary pieces come back as ``<unk>``.

Spacing is not stored per token. Decoding puts spaces back by fixed rules (none before ``.``,
none inside ``12.5`` or ``m/s`` ...); where the text departs from those rules, encode emits a
``<sp>`` or ``<nosp>`` marker before the piece, so the round trip stays exact at the cost of an
extra token only in the unusual spots.
"""

from __future__ import annotations

import operator
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from silog.logformat.taxonomy import INTENTS


class TokenizerError(Exception):
    """A bad vocabulary, payload, argument or token id."""


PAD, UNK, BOS, EOS = "<pad>", "<unk>", "<bos>", "<eos>"
STEP_TAGS: tuple[str, ...] = ("<perceive>", "<predict>", "<judge>", "<plan>")
STEP_HEADERS: tuple[str, ...] = ("Perceive:", "Predict:", "Judge:", "Plan:")
INTENT_OPEN, INTENT_CLOSE = "<intent>", "</intent>"
# RouteCommand.msg order: UNKNOWN=0, GO_STRAIGHT=1, GO_LEFT=2, GO_RIGHT=3.
ROUTE_NAMES: tuple[str, ...] = ("UNKNOWN", "GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")
ROUTE_WORDS: tuple[str, ...] = tuple(f"route_{name.lower()}" for name in ROUTE_NAMES)
QUESTION, ANSWER = "<q>", "<a>"
SPACE, NO_SPACE = "<sp>", "<nosp>"
# Always present so a number encodes whatever the corpus held.
NUMBER_TOKENS: tuple[str, ...] = (*"0123456789", ".")

SPECIAL_TOKENS: tuple[str, ...] = (
    PAD,
    UNK,
    BOS,
    EOS,
    *STEP_TAGS,
    INTENT_OPEN,
    INTENT_CLOSE,
    *INTENTS,
    *ROUTE_WORDS,
    QUESTION,
    ANSWER,
    SPACE,
    NO_SPACE,
    *NUMBER_TOKENS,
)

JSON_FORMAT = "silog.planner.word_tokenizer"
JSON_VERSION = 1

_HEADER_TO_TAG = dict(zip(STEP_HEADERS, STEP_TAGS, strict=True))
_RENDER = {
    **dict(zip(STEP_TAGS, STEP_HEADERS, strict=True)),
    INTENT_OPEN: "<INTENT>",
    INTENT_CLOSE: "</INTENT>",
}
# Atomic although they contain underscores, also in free text.
_ATOMIC_WORDS = frozenset((*INTENTS, *ROUTE_WORDS))
_SKIPPED_ON_DECODE = frozenset((PAD, BOS, EOS))
_MARKERS = frozenset((SPACE, NO_SPACE))

# Case-sensitive on purpose: "the plan: ..." in a VQA answer is prose, not a step header.
_STEP_HEADER = re.compile(r"\b(?:Perceive|Predict|Judge|Plan):")
# Applied to lower-cased text. Every non-space character lands in exactly one piece.
_PIECE = re.compile(
    r"</?intent>|<q>|<a>"
    r"|[0-9]"
    r"|[^\W\d_]+(?:_[^\W\d_]+)*"
    r"|\S"
)

_DIGITS = frozenset("0123456789")
_NO_SPACE_BEFORE = frozenset({".", ",", ";", ":", "!", "?", ")", "]", "}", "%", "°", "…"})
_NO_SPACE_AFTER = frozenset({"(", "[", "{"})
_JOINERS = frozenset({"/", "_", "^"})  # m/s, go_straight, m/s^2
_CONTRACTIONS = frozenset({"s", "t", "d", "m", "re", "ve", "ll"})


@dataclass(frozen=True)
class _Piece:
    token: str
    space_before: bool


def _plain_pieces(part: str, space_before: bool) -> tuple[list[_Piece], bool]:
    """Pieces of text holding no step header, and whether it ends in whitespace."""
    lowered = part.lower()
    pieces: list[_Piece] = []
    end = 0
    for match in _PIECE.finditer(lowered):
        space_before = space_before or match.start() > end
        end = match.end()
        word = match.group()
        if len(word) > 1 and "_" in word and word not in _ATOMIC_WORDS:
            # An unknown snake_case word is its parts, so "go_straight" needs no new entry.
            for i, sub in enumerate(word.split("_")):
                if i:
                    pieces.append(_Piece("_", False))
                pieces.append(_Piece(sub, space_before and i == 0))
        else:
            pieces.append(_Piece(word, space_before))
        space_before = False
    return pieces, space_before or end < len(lowered)


def _pieces(text: str) -> list[_Piece]:
    pieces: list[_Piece] = []
    space = False
    start = 0
    for header in _STEP_HEADER.finditer(text):
        plain, space = _plain_pieces(text[start : header.start()], space)
        pieces += plain
        pieces.append(_Piece(_HEADER_TO_TAG[header.group()], space))
        space = False
        start = header.end()
    pieces += _plain_pieces(text[start:], space)[0]
    # The span is always three tokens, which constrained decoding and the span mask rely on.
    return [
        _Piece(p.token, False)
        if p.token == INTENT_CLOSE or (i > 0 and pieces[i - 1].token == INTENT_OPEN)
        else p
        for i, p in enumerate(pieces)
    ]


def _is_word(token: str) -> bool:
    return token == UNK or token in _ATOMIC_WORDS or token[:1].isalpha()


def _quote_roles(tokens: Sequence[str]) -> list[str]:
    """Per token: "apostrophe", "open", "close" or "" (not a quote character)."""
    roles = [""] * len(tokens)
    inside = False
    for i, token in enumerate(tokens):
        if token not in ("'", '"'):
            continue
        before = tokens[i - 1] if i else ""
        after = tokens[i + 1] if i + 1 < len(tokens) else ""
        if token == "'" and _is_word(before) and after in _CONTRACTIONS:
            roles[i] = "apostrophe"  # ego's, don't
        else:
            roles[i] = "close" if inside else "open"
            inside = not inside
    return roles


def _default_spaces(tokens: Sequence[str]) -> list[bool]:
    """Whether decoding puts a space before each token when no marker says otherwise."""
    roles = _quote_roles(tokens)
    spaces = [False] * len(tokens)
    for i in range(1, len(tokens)):
        before2 = tokens[i - 2] if i >= 2 else ""
        before, token = tokens[i - 1], tokens[i]
        after = tokens[i + 1] if i + 1 < len(tokens) else ""
        glued = (
            before in _NO_SPACE_AFTER
            or token in _NO_SPACE_BEFORE
            or before in _JOINERS
            or token in _JOINERS
            or before == INTENT_OPEN
            or token == INTENT_CLOSE
            or before == "-"  # u-turn, -12, 5-10
            or (before == "+" and token in _DIGITS)
            or (before in _DIGITS and token in _DIGITS)
            or (before2 in _DIGITS and before == "." and token in _DIGITS)  # 12.5
            or roles[i] in ("apostrophe", "close")
            or roles[i - 1] in ("apostrophe", "open")
        )
        if glued:
            continue
        if token == "-":
            # Glued as a hyphen or a range, apart as the sign of a number after a word.
            word_before = _is_word(before)
            spaces[i] = (word_before and after in _DIGITS) or not (word_before or before in _DIGITS)
        else:
            spaces[i] = True
    return spaces


def _render(tokens: Sequence[str], spaces: Sequence[bool]) -> str:
    out: list[str] = []
    for i, (token, space) in enumerate(zip(tokens, spaces, strict=True)):
        if i and space:
            out.append(" ")
        out.append(_RENDER.get(token, token))
    return "".join(out)


def canonical_text(text: str) -> str:
    """The form ``decode(encode(text))`` gives back when every word is in the vocabulary."""
    pieces = _pieces(text)
    return _render([p.token for p in pieces], [p.space_before for p in pieces])


@dataclass(frozen=True)
class WordTokenizer:
    """Special tokens first in the fixed order of ``SPECIAL_TOKENS``, then corpus words."""

    vocab: tuple[str, ...]
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.vocab, str) or not all(isinstance(t, str) for t in self.vocab):
            raise TokenizerError("vocab must be a sequence of strings")
        vocab = tuple(self.vocab)
        object.__setattr__(self, "vocab", vocab)
        if vocab[: len(SPECIAL_TOKENS)] != SPECIAL_TOKENS:
            raise TokenizerError(
                "vocab does not start with this version's special tokens (taxonomy or layout "
                "changed?)"
            )
        if len(set(vocab)) != len(vocab):
            duplicates = sorted(t for t, n in Counter(vocab).items() if n > 1)
            raise TokenizerError(f"duplicate vocab entries: {duplicates[:5]}")
        for word in vocab[len(SPECIAL_TOKENS) :]:
            # A word that does not tokenize to itself could never be produced by encode.
            if [p.token for p in _pieces(word)] != [word]:
                raise TokenizerError(f"vocab entry {word!r} is not a single lower-case word")
        object.__setattr__(self, "_index", {token: i for i, token in enumerate(vocab)})

    @classmethod
    def train(
        cls, texts: Iterable[str], *, min_freq: int = 2, max_size: int = 4000
    ) -> WordTokenizer:
        """Corpus words by descending count, ties alphabetical, so the vocab is a function of
        the multiset of texts (their order does not matter)."""
        if min_freq < 1:
            raise TokenizerError(f"min_freq must be >= 1, got {min_freq}")
        if max_size < len(SPECIAL_TOKENS):
            raise TokenizerError(
                f"max_size {max_size} is below the {len(SPECIAL_TOKENS)} special tokens"
            )
        fixed = frozenset(SPECIAL_TOKENS)
        counts: Counter[str] = Counter()
        for text in texts:
            counts.update(p.token for p in _pieces(text) if p.token not in fixed)
        ranked = sorted(
            (word for word, n in counts.items() if n >= min_freq), key=lambda w: (-counts[w], w)
        )
        return cls(SPECIAL_TOKENS + tuple(ranked[: max_size - len(SPECIAL_TOKENS)]))

    # ------------------------------------------------------------------------ encode / decode
    def encode(self, text: str) -> list[int]:
        """Token ids of ``text``; no <bos>/<eos> is added."""
        pieces = _pieces(text)
        tokens = [p.token if p.token in self._index else UNK for p in pieces]
        # Defaults are computed on what decode will see (<unk> included), so they agree.
        defaults = _default_spaces(tokens)
        ids: list[int] = []
        for i, (token, piece) in enumerate(zip(tokens, pieces, strict=True)):
            if i and piece.space_before != defaults[i]:
                ids.append(self._index[SPACE if piece.space_before else NO_SPACE])
            ids.append(self._index[token])
        return ids

    def decode(self, ids: Sequence[int]) -> str:
        """Canonical text of ``ids``; <pad>, <bos> and <eos> are skipped."""
        tokens: list[str] = []
        forced: list[bool | None] = []
        marker: bool | None = None
        for raw in ids:
            token = self._token(raw)
            if token in _SKIPPED_ON_DECODE:
                continue
            if token in _MARKERS:
                # A stray marker from a model (leading, trailing, doubled) only sets the next gap.
                marker = token == SPACE
                continue
            tokens.append(token)
            forced.append(marker)
            marker = None
        defaults = _default_spaces(tokens)
        spaces = [d if f is None else f for d, f in zip(defaults, forced, strict=True)]
        return _render(tokens, spaces)

    def _token(self, token_id: int) -> str:
        try:
            index = operator.index(token_id)
        except TypeError:
            raise TokenizerError(f"token id {token_id!r} is not an integer") from None
        if isinstance(token_id, bool) or not 0 <= index < len(self.vocab):
            raise TokenizerError(
                f"token id {token_id!r} outside the vocabulary of {len(self.vocab)}"
            )
        return self.vocab[index]

    def token_id(self, token: str) -> int:
        try:
            return self._index[token]
        except KeyError:
            raise TokenizerError(f"{token!r} is not in the vocabulary") from None

    # ------------------------------------------------------------------------ persistence
    def to_json(self) -> dict[str, Any]:
        return {"format": JSON_FORMAT, "version": JSON_VERSION, "vocab": list(self.vocab)}

    @classmethod
    def from_json(cls, data: Any) -> WordTokenizer:
        if not isinstance(data, dict):
            raise TokenizerError(f"tokenizer payload must be an object, got {type(data).__name__}")
        if data.get("format") != JSON_FORMAT:
            raise TokenizerError(f"not a word tokenizer payload (format {data.get('format')!r})")
        if data.get("version") != JSON_VERSION:
            raise TokenizerError(f"unsupported tokenizer version {data.get('version')!r}")
        vocab = data.get("vocab")
        if not isinstance(vocab, list):
            raise TokenizerError("tokenizer payload has no vocab list")
        return cls(tuple(vocab))

    # ------------------------------------------------------------------------ special ids
    @property
    def vocab_size(self) -> int:
        return len(self.vocab)

    @property
    def pad_id(self) -> int:
        return self._index[PAD]

    @property
    def unk_id(self) -> int:
        return self._index[UNK]

    @property
    def bos_id(self) -> int:
        return self._index[BOS]

    @property
    def eos_id(self) -> int:
        return self._index[EOS]

    @property
    def intent_open_id(self) -> int:
        return self._index[INTENT_OPEN]

    @property
    def intent_close_id(self) -> int:
        return self._index[INTENT_CLOSE]

    @property
    def question_id(self) -> int:
        return self._index[QUESTION]

    @property
    def answer_id(self) -> int:
        return self._index[ANSWER]

    @property
    def intent_token_ids(self) -> tuple[int, ...]:
        """The 20 intent-name ids in taxonomy order: row k is intent index k."""
        return tuple(self._index[name] for name in INTENTS)

    @property
    def step_token_ids(self) -> tuple[int, ...]:
        return tuple(self._index[tag] for tag in STEP_TAGS)

    @property
    def plan_tag_id(self) -> int:
        """The Plan step's tag (``Plan:`` in the text)."""
        return self._index[STEP_TAGS[-1]]

    def route_token_id(self, route: str) -> int:
        """The id of a routing command, by its RouteCommand name (``GO_LEFT``, any case)."""
        name = route.strip().upper()
        if name not in ROUTE_NAMES:
            raise TokenizerError(f"unknown route {route!r}; expected one of {ROUTE_NAMES}")
        return self._index[f"route_{name.lower()}"]
