"""Every reader of messages decodes through silog.logs.decoding: a message its schema does not
decode is a located error of that reader's kind, never a traceback from the CDR decoder."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.converters.wod.submission_export import collect_predictions
from silog.eval.collect import EvalLogError, training_clips
from silog.log_reader import LogError, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.planner.dataset import DatasetError, clip_from_messages
from silog.schema_decoder import SchemaDecoder
from tests.wod_builders import sequence_frames, write_shards

GARBAGE = b"\x00\x01\x00\x00\xff"  # a CDR header and one byte: no ClipLabel decodes from it


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A converted log whose /label/clip messages, and a plan run's trajectory beside them,
    hold bytes their schema does not decode."""
    root = tmp_path_factory.mktemp("decoding")
    sequence = "7" * 32
    convert_wod(
        write_shards(root / "in", sequence_frames(sequence, 6), shards=1),
        ConvertOptions(out_dir=root / "logs"),
    )
    target = root / "damaged.mcap"
    with LogWriter(target) as log:
        for schema, channel, message in iter_raw_messages(log_path(root / "logs", sequence)):
            if channel.topic == topics.LABEL_CLIP:
                message = dataclasses.replace(message, data=GARBAGE)
                plan = dataclasses.replace(channel, topic=topics.plan_trajectory_topic("r"))
                log.copy_message(schema, plan, message)
            log.copy_message(schema, channel, message)
    return target


def test_evaluation_names_the_log_and_topic(damaged: Path) -> None:
    with pytest.raises(EvalLogError, match=f"{topics.LABEL_CLIP} message does not decode"):
        training_clips([damaged])


def test_the_planner_dataset_names_the_log_topic_and_time(damaged: Path) -> None:
    group = list(iter_raw_messages(damaged))
    first = next(m.log_time for _, c, m in group if c.topic == topics.LABEL_CLIP)
    at_first = [(s, c, m) for s, c, m in group if m.log_time == first]
    with pytest.raises(DatasetError, match=rf"does not decode .*\(at t={first} ns\)"):
        clip_from_messages(damaged, at_first, (32, 32), SchemaDecoder())


def test_the_submission_export_names_the_log_and_topic(damaged: Path) -> None:
    topic = topics.plan_trajectory_topic("r")
    with pytest.raises(LogError, match=f"{damaged}: a {topic} message does not decode"):
        collect_predictions([read_summary(damaged)], "r", {"any"})
