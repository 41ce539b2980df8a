"""Seeded, time-bounded fuzzing of the inputs silog reads: WOD shards, checkpoints, label files
and mapping YAML, each flipped, truncated and spliced at hundreds of positions.

Each case asserts: no traceback (only the documented typed errors), the documented exit code,
a located message (file, and offset/line/field), nothing partial under a final name, the input
left untouched, and every sequence the damage cannot reach byte-identical to a clean run. MCAP
logs are fuzzed through info, index build and export here, beside their variant matrix in
tests/test_log_reading.py. Every kind stops early when its time
budget is spent (a slow machine runs fewer cases, never a longer suite); the seeds make a failure
reproducible.
"""

from __future__ import annotations

import hashlib
import json
import random
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from silog.annotate.imported import LabelFileError, load_label_file
from silog.cli import main
from silog.converters.rosbag.mapping import MappingError, load_mapping
from silog.converters.wod.catalog import catalog_split
from silog.converters.wod.convert import ConvertOptions, convert_wod
from silog.converters.wod.tfrecord import RECORD_OVERHEAD
from silog.log_reader import is_complete_mcap
from silog.planner.checkpoint import (
    MANIFEST,
    STATE_JSON,
    WEIGHTS,
    CheckpointError,
    load_checkpoint,
    read_train_state,
)
from tests.hostile_builders import tiny_checkpoint, train_state
from tests.replay_helpers import make_log
from tests.rosbag_builders import write_mapping
from tests.wod_builders import sequence_frames, write_shards

SEED = 19
BUDGET_S = {"shards": 40.0, "checkpoint": 10.0, "labels": 6.0, "mapping": 4.0, "logs": 18.0}
CASES = {"shards": 160, "checkpoint": 240, "labels": 400, "mapping": 200, "logs": 300}


def mutations(data: bytes, cases: int, seed: int) -> Iterator[tuple[str, bytes]]:
    """Byte flips, truncations and splices (a copy of one span pasted over another), at
    positions drawn uniformly, plus the ends, which random draws rarely hit."""
    rng = random.Random(seed)
    size = len(data)
    yield "empty", b""
    yield "last-byte-cut", data[:-1]
    for number in range(cases - 2):
        kind = ("flip", "flip", "truncate", "splice")[number % 4]
        at = rng.randrange(size)
        if kind == "flip":
            mutated = bytearray(data)
            mutated[at] ^= 1 << rng.randrange(8)
            yield f"flip@{at}", bytes(mutated)
        elif kind == "truncate":
            yield f"truncate@{at}", data[:at]
        else:
            length = rng.randrange(1, 64)
            source = rng.randrange(size)
            piece = data[source : source + length]
            yield f"splice@{at}<-{source}+{length}", data[:at] + piece + data[at + len(piece) :]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Budget:
    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.deadline = time.monotonic() + BUDGET_S[kind]
        self.handled = 0

    def spent(self) -> bool:
        return time.monotonic() > self.deadline

    def report(self) -> None:
        print(f"fuzz {self.kind}: {self.handled} cases handled")  # shown with -s / -rA


# ------------------------------------------------------------------------------------------------
# shards


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz-shards")
    ids = [f"{n:032x}" for n in range(4)]
    frames = [f for i in ids for f in sequence_frames(i, 6)]
    write_shards(root / "clean", frames, shards=2)
    convert_wod([root / "clean"], ConvertOptions(out_dir=root / "baseline"))
    return root


def _reach(shards: list[Path], shard_index: int, position: int) -> set[str]:
    """Sequences damage in [position, end_of_damage) of one shard can touch: the record holding
    it and, since its header may be hit (the rest of the shard lost), every later record."""
    catalog = catalog_split(shards)
    reached = set()
    for sequence_id, records in catalog.sequences.items():
        for record in records:
            if record.shard == shard_index and record.offset + record.length + RECORD_OVERHEAD > (
                position
            ):
                reached.add(sequence_id)
    return reached


def test_fuzz_shards(split: Path, tmp_path: Path) -> None:
    clean = sorted((split / "clean").iterdir())
    budget = Budget("shards")
    runner = CliRunner()
    for case_number, (target_index, (label, mutated)) in enumerate(_shard_cases(clean)):
        if budget.spent():
            break
        work = tmp_path / f"case{case_number}"
        shutil.copytree(split / "clean", work / "in")
        target = work / "in" / clean[target_index].name
        target.write_bytes(mutated)
        before = _sha(target)
        result = runner.invoke(
            main,
            [
                "convert",
                "wod",
                str(work / "in"),
                "--out",
                str(work / "out"),
                "--json",
                "--annotator",
                "rules",
            ],
        )
        where = f"{label} of {target.name}"
        assert not result.exception or isinstance(result.exception, SystemExit), (
            where,
            result.exception,
        )
        assert result.exit_code in (0, 1, 3), (where, result.output)
        assert _sha(target) == before, where  # the input is never touched
        out = work / "out"
        logs = sorted(out.glob("*.mcap")) if out.exists() else []
        assert not list(out.glob(".*partial")) if out.exists() else True, where
        assert all(is_complete_mcap(p) for p in logs), where
        if result.exit_code == 1:
            assert "error:" in result.output, (where, result.output)
        else:
            report = json.loads(result.output[result.output.index("{") :])
            for issue in report["issues"]:  # located: file, and offset or frame
                assert issue["path"] and (issue["offset"] is not None or issue["frame"]), issue
            # Exit 3 lists what was skipped; exit 0 means nothing was found wrong (only a cut
            # exactly at a record boundary that takes a sequence's last frames looks whole).
            assert bool(report["issues"]) == (result.exit_code == 3), (where, report["issues"])
            first_diff = _first_difference(mutated, clean[target_index].read_bytes())
            reached = _reach(clean, target_index, first_diff)
            for log in logs:
                if log.stem not in reached:  # out of the damage's reach: identical bytes
                    assert log.read_bytes() == (split / "baseline" / log.name).read_bytes(), (
                        where,
                        log.name,
                    )
            for baseline in (split / "baseline").glob("*.mcap"):
                if baseline.stem not in reached:  # ... and not lost
                    assert (out / baseline.name).is_file(), (where, baseline.name)
        shutil.rmtree(work)
        budget.handled += 1
    budget.report()
    assert budget.handled >= 40


def _first_difference(mutated: bytes, original: bytes) -> int:
    for index, (a, b) in enumerate(zip(mutated, original, strict=False)):
        if a != b:
            return index
    return min(len(mutated), len(original))


def _shard_cases(clean: list[Path]) -> Iterator[tuple[int, tuple[str, bytes]]]:
    per_shard = [
        mutations(p.read_bytes(), CASES["shards"] // 2, SEED + i) for i, p in enumerate(clean)
    ]
    while True:
        produced = False
        for index, cases in enumerate(per_shard):
            case = next(cases, None)
            if case is not None:
                produced = True
                yield index, case
        if not produced:
            return


# ------------------------------------------------------------------------------------------------
# checkpoints and training state


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_checkpoint(tmp_path_factory.mktemp("fuzz-checkpoint") / "ckpt")


def _expect_located(call: Callable[[], object], error: type[Exception], path: Path) -> bool:
    """True when ``call`` succeeded; else its error must be ``error`` naming ``path``."""
    try:
        call()
    except error as exc:
        assert str(exc).startswith(str(path.parent)), str(exc)
        return False
    return True


def test_fuzz_checkpoint_manifest_weights_and_state(checkpoint: Path, tmp_path: Path) -> None:
    work = tmp_path / "ckpt"
    shutil.copytree(checkpoint, work)
    (tmp_path / "state").mkdir()
    train_state(tmp_path / "state")
    budget = Budget("checkpoint")  # after the set-up, which a loaded machine makes slow
    targets = [
        (work / MANIFEST, lambda: load_checkpoint(work)),
        (work / WEIGHTS, lambda: load_checkpoint(work)),
        (tmp_path / "state" / STATE_JSON, lambda: read_train_state(tmp_path / "state")),
    ]
    loaded_after_damage = 0
    per_target = CASES["checkpoint"] // len(targets)
    for number, (path, call) in enumerate(targets):
        original = path.read_bytes()
        for label, mutated in mutations(original, per_target, SEED + 100 + number):
            if budget.spent():
                break
            path.write_bytes(mutated)
            ok = _expect_located(call, CheckpointError, path)
            if ok and mutated != original and path.name != STATE_JSON:
                # Only content-preserving damage may load (whitespace in the manifest); the
                # weights are hashed, the manifest hashes its own content.
                assert path.name == MANIFEST, label
                assert json.loads(mutated) == json.loads(original), label
                loaded_after_damage += 1
            budget.handled += 1
        path.write_bytes(original)
    budget.report()
    assert budget.handled >= 60
    assert load_checkpoint(work).preset == "tiny"  # the restored files load again


# ------------------------------------------------------------------------------------------------
# label files and mapping YAML


def _label_lines() -> bytes:
    lines = []
    for index in range(12):
        lines.append(
            {
                "frame_name": f"{'a' * 32}-{index:03d}",
                "intent": ["cruising", "yielding", None][index % 3],
                "confidence": 0.5 + index / 40,
                "cot": {"perceive": "a car\u2028ahead", "predict": "p", "judge": "j", "plan": "q"},
                "vqa": [{"category": "existence", "question": "a car?", "answer": "yes"}],
                "counterfactual": None,
            }
        )
    return ("\n".join(json.dumps(x, ensure_ascii=False) for x in lines) + "\n").encode()


def test_fuzz_label_files(tmp_path: Path) -> None:
    budget = Budget("labels")
    path = tmp_path / "labels.jsonl"
    original = _label_lines()
    path.write_bytes(original)
    assert len(load_label_file(path)) == 12
    for _label, mutated in mutations(original, CASES["labels"], SEED + 200):
        if budget.spent():
            break
        path.write_bytes(mutated)
        try:
            labels = load_label_file(path)
        except LabelFileError as exc:
            head = str(exc).split(": ", 1)[0]
            assert head.startswith(f"{path}:") and head.rsplit(":", 1)[1].isdigit(), str(exc)
        else:
            assert all(0.0 <= x.proposal.confidence <= 1.0 for x in labels.values())
            # Whatever was accepted can be written out as UTF-8 (no lone surrogates).
            for label in labels.values():
                cot, vqa = label.proposal.cot, label.proposal.vqa
                texts = [cot.perceive, cot.predict, cot.judge, cot.plan]
                texts += [t for pair in vqa for t in (pair.category, pair.question, pair.answer)]
                "".join(texts).encode("utf-8")
        budget.handled += 1
    budget.report()
    assert budget.handled >= 100


def test_fuzz_mapping_yaml(tmp_path: Path) -> None:
    budget = Budget("mapping")
    path = write_mapping(tmp_path / "mapping.yaml")
    original = path.read_bytes()
    for _label, mutated in mutations(original, CASES["mapping"], SEED + 300):
        if budget.spent():
            break
        path.write_bytes(mutated)
        try:
            load_mapping(path)
        except MappingError as exc:
            assert str(exc).startswith(str(path)), str(exc)
        budget.handled += 1
    budget.report()
    assert budget.handled >= 50


# ------------------------------------------------------------------------------------------------
# MCAP logs


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("fuzz-log"), 3)


def _log_commands(log: Path, work: Path) -> list[tuple[str, list[str], Path | None]]:
    """The commands each damaged log goes through, with the folder each writes (None: none)."""
    windows = work / "windows.jsonl"
    windows.write_text(json.dumps({"log": str(log), "t_start": 0.0, "t_end": 1e6}) + "\n")
    return [
        ("info", ["info", str(log), "--json"], None),
        (
            "index build",
            ["index", "build", str(log), "--index", str(work / "index")],
            work / "index",
        ),
        (
            "export",
            ["export", "--windows", str(windows), "--out", str(work / "cuts")],
            work / "cuts",
        ),
    ]


def test_fuzz_mcap_logs(small_log: Path, tmp_path: Path) -> None:
    """info, index build and export of a flipped, truncated or spliced log: exit 0 (the damage
    is in bytes no check covers, e.g. an image's pixels), 1 (the only log unreadable) or 3 (cut
    short and read up to the cut); never a traceback; the file named with where it is damaged;
    only complete logs under final names; the log itself untouched."""
    budget = Budget("logs")
    runner = CliRunner()
    exits: dict[int, int] = {}
    runs: dict[str, int] = {}
    for case_number, (label, mutated) in enumerate(
        mutations(small_log.read_bytes(), CASES["logs"], SEED)
    ):
        if budget.spent():
            break
        work = tmp_path / f"case{case_number}"
        work.mkdir()
        log = work / small_log.name
        log.write_bytes(mutated)
        before = _sha(log)
        for command, args, writes in _log_commands(log, work):
            if command == "index build" and case_number % 3:
                continue  # DuckDB makes it ~10x the others: every third case, to fit the budget
            runs[command] = runs.get(command, 0) + 1
            result = runner.invoke(main, args)
            where = f"{command}: {label}"
            assert not result.exception or isinstance(result.exception, SystemExit), (
                where,
                result.exception,
            )
            assert result.exit_code in (0, 1, 3), (where, result.output)
            exits[result.exit_code] = exits.get(result.exit_code, 0) + 1
            flat = " ".join(result.output.split())  # rich wraps long lines
            if result.exit_code:
                assert str(log) in flat, (where, result.output)  # located: the file ...
                assert "byte" in flat or "empty" in flat or "not an MCAP" in flat, (where, flat)
            if writes is not None and writes.exists():
                written = [p for p in writes.rglob("*") if p.is_file()]
                assert not [p for p in written if "partial" in p.name], (where, written)
                assert all(is_complete_mcap(p) for p in written if p.suffix == ".mcap"), where
            assert _sha(log) == before, where  # the input is never touched
        shutil.rmtree(work)
        budget.handled += 1
    budget.report()
    print(f"fuzz logs: runs {runs}, exit codes {dict(sorted(exits.items()))}")
    assert budget.handled >= 100
