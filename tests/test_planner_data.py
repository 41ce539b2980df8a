"""The planner's data layer on real logs: synthetic shards, converted and relabelled by silog."""

from __future__ import annotations

import io
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from silog.annotate.choice import AnnotatorChoice
from silog.annotate.relabel import relabel_log
from silog.converters.wod.convert import ConvertOptions, convert_wod
from silog.converters.wod.frame import CameraName
from silog.log_reader import iter_raw_messages
from silog.logformat.log_writer import LogWriter
from silog.planner import image_cache
from silog.planner.dataset import (
    FRONT_CAMERAS,
    ROUTES,
    ClipArrays,
    DatasetError,
    clips_in_windows,
    load_clips,
    sequence_windows,
    split_by_log,
)
from silog.queries.build import build_index
from silog.queries.engine import IndexQuery
from silog.synth import SynthConfig, generate_wod_split
from silog.windows import read_window_spans, write_windows
from tests.readback import read_log

SIZE = (32, 64)
FRONT = (CameraName.FRONT_LEFT, CameraName.FRONT, CameraName.FRONT_RIGHT)


@dataclass(frozen=True)
class Data:
    root: Path
    val: list[Path]  # two validation sequences, 9 clips each (8 on the grid, 1 rated frame)
    test: list[Path]  # one test-split sequence (no futures)
    relabelled: list[Path]  # the val logs with the synthetic ground truth imported
    unlabelled: Path  # converted with --annotator none


def _convert(shards: list[Path], out: Path, annotator: AnnotatorChoice | None = None) -> list[Path]:
    options = ConvertOptions(out_dir=out, cameras=FRONT, annotator=annotator or AnnotatorChoice())
    convert_wod(shards, options)
    return sorted(out.glob("*.mcap"))


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    root = tmp_path_factory.mktemp("planner_data")
    common = {"shards": 1, "image_size": (160, 120)}
    val = generate_wod_split(
        SynthConfig(root / "val", "val", sequences=2, frames_per_sequence=40, **common)
    )
    test = generate_wod_split(
        SynthConfig(root / "test", "test", sequences=1, frames_per_sequence=20, **common)
    )
    val_logs = _convert(val.shard_paths, root / "logs" / "val")
    choice = AnnotatorChoice("import", val.ground_truth_path)
    (root / "logs" / "gt").mkdir()
    relabelled = []
    for log in val_logs:
        target = root / "logs" / "gt" / log.name
        relabel_log(log, target, choice.for_sequence(log.stem))
        relabelled.append(target)
    (unlabelled,) = _convert(test.shard_paths, root / "bare", AnnotatorChoice("none"))
    return Data(
        root,
        val_logs,
        _convert(test.shard_paths, root / "logs" / "test"),
        relabelled,
        unlabelled,
    )


@pytest.fixture(scope="module")
def val_clips(data: Data) -> ClipArrays:
    return load_clips(data.val, data.root / "cache", SIZE)


def _reference_image(jpeg: bytes, size: tuple[int, int]) -> np.ndarray:
    """The documented downscale, written out independently of the module."""
    height, width = size
    with Image.open(io.BytesIO(jpeg)) as image:
        image.draft("RGB", (width, height))
        image = image.convert("RGB")
        # Centre crop to the target's aspect, then resize.
        scale = min(image.width / width, image.height / height)
        left, top = (image.width - width * scale) / 2, (image.height - height * scale) / 2
        box = (round(left), round(top), round(left + width * scale), round(top + height * scale))
        image = image.resize((width, height), Image.Resampling.BILINEAR, box=box)
    return np.asarray(image)


def _cache_files(cache: Path) -> dict[Path, tuple[int, int]]:
    """Inode and mtime per file: every cache write renames a new file into place. The
    concatenations' mtimes are left out, as loading touches them to mark them recently used."""
    return {
        p: (p.stat().st_ino, 0 if p.parent.name == "sets" else p.stat().st_mtime_ns)
        for p in cache.rglob("*")
        if p.is_file()
    }


def test_shapes_dtypes_and_contents_follow_the_labels(data: Data, val_clips: ClipArrays) -> None:
    c = val_clips
    n = len(c)
    assert n == 18  # per log 8 clips on the 2 Hz grid plus its off-grid rated frame
    assert isinstance(c.images, np.memmap) and not c.images.flags.writeable
    expected = {
        "images": ((n, 3, *SIZE, 3), np.uint8),
        "past": ((n, 16, 6), np.float32),
        "future": ((n, 20, 2), np.float32),
        "has_future": ((n,), np.bool_),
        "pose": ((n, 3), np.float64),
        "time_ns": ((n,), np.int64),
        "route": ((n,), np.int64),
        "intent": ((n,), np.int64),
        "pseudo_label": ((n,), np.bool_),
        "speed": ((n,), np.float32),
        "log_index": ((n,), np.int64),
        "clip_index": ((n,), np.int64),
    }
    for name, (shape, dtype) in expected.items():
        array = getattr(c, name)
        assert (array.shape, array.dtype) == (shape, dtype), name
    assert c.log_paths == tuple(data.val)
    position = 0
    for log_index, log in enumerate(data.val):
        labels = read_log(log)["/label/clip"]
        for t, label in labels:
            i = position
            assert (c.log_index[i], c.clip_index[i], c.time_ns[i]) == (
                log_index,
                label.clip_index,
                t,
            )
            assert c.frame_names[i] == label.frame_name
            past = np.stack(
                [label.past.pos_x, label.past.pos_y, label.past.vel_x, label.past.vel_y,
                 label.past.accel_x, label.past.accel_y], axis=1
            )  # fmt: skip
            np.testing.assert_array_equal(c.past[i], past)
            np.testing.assert_array_equal(c.future[i, :, 0], label.future.pos_x)
            np.testing.assert_array_equal(c.future[i, :, 1], label.future.pos_y)
            assert c.has_future[i]
            assert ROUTES[c.route[i]] == label.route_command
            assert c.intent[i] == label.intent_index
            assert c.pseudo_label[i] == (label.intent_source == "rules" and label.needs_llm)
            assert c.cot_texts[i] == label.cot_text
            assert c.vqa[i] == tuple((p.question, p.answer) for p in label.vqa)
            assert (c.lon_actions[i], c.lat_actions[i]) == (label.lon_action, label.lat_action)
            assert c.speed[i] == pytest.approx(
                math.hypot(label.past.vel_x[-1], label.past.vel_y[-1])
            )
            position += 1
    assert position == n


def test_clips_follow_the_given_log_order(data: Data, val_clips: ClipArrays) -> None:
    backwards = load_clips(data.val[::-1], data.root / "cache", SIZE)
    assert backwards.log_paths == tuple(data.val[::-1])
    assert backwards.frame_names == val_clips.frame_names[9:] + val_clips.frame_names[:9]
    np.testing.assert_array_equal(backwards.images[:9], val_clips.images[9:])
    for log in range(2):
        assert list(backwards.clip_index[backwards.log_index == log]) == list(range(9))


def test_images_are_the_downscaled_jpegs_at_the_clip_time(
    data: Data, val_clips: ClipArrays
) -> None:
    log = data.val[1]
    jpegs = {
        (channel.topic, message.log_time): message
        for _, channel, message in iter_raw_messages(log)
        if channel.topic.endswith("/image")
    }
    decoded = {k: v for k, v in read_log(log).items() if k.endswith("/image")}
    for i in np.flatnonzero(val_clips.log_index == 1):
        t = int(val_clips.time_ns[i])
        assert any(key[1] == t for key in jpegs)
        for camera_number, camera in enumerate(FRONT_CAMERAS):
            topic = f"/camera/{camera}/image"
            (message,) = [m for time, m in decoded[topic] if time == t]
            np.testing.assert_array_equal(
                val_clips.images[i, camera_number], _reference_image(bytes(message.data), SIZE)
            )


def test_pose_is_odom_to_base_link_on_tf(data: Data, val_clips: ClipArrays) -> None:
    for log_index, log in enumerate(data.val):
        tf = dict(read_log(log)["/tf"])
        for i in np.flatnonzero(val_clips.log_index == log_index):
            (transform,) = tf[int(val_clips.time_ns[i])].transforms
            assert (transform.header.frame_id, transform.child_frame_id) == ("odom", "base_link")
            q, p = transform.transform.rotation, transform.transform.translation
            yaw = 2.0 * math.atan2(q.z, q.w)  # planar: rotation about z only
            yaw = math.atan2(math.sin(yaw), math.cos(yaw))
            np.testing.assert_allclose(val_clips.pose[i], [p.x, p.y, yaw], atol=1e-9)
    assert np.ptp(val_clips.pose[:, 0]) > 1.0  # the ego moved: not a constant


def test_a_second_load_maps_the_cache_without_decoding(data: Data, tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    before = image_cache.jpeg_decodes()
    first = load_clips(data.val, tmp_path, SIZE, progress=lambda d, t: calls.append((d, t)))
    assert image_cache.jpeg_decodes() - before == 3 * len(first)
    assert calls == [(0, 2), (1, 2), (2, 2)]
    files = _cache_files(tmp_path)
    assert len(files) == 5  # images + metadata per log, one concatenation
    second = load_clips(data.val, tmp_path, SIZE)
    assert image_cache.jpeg_decodes() - before == 3 * len(first)  # nothing decoded again
    assert _cache_files(tmp_path) == files
    np.testing.assert_array_equal(first.images, second.images)
    assert second.data_hash == first.data_hash and second.frame_names == first.frame_names
    np.testing.assert_array_equal(first.past, second.past)
    np.testing.assert_array_equal(first.pose, second.pose)
    single = load_clips(data.val[:1], tmp_path, SIZE)  # one log: its own entry, mapped directly
    assert isinstance(single.images, np.memmap) and image_cache.jpeg_decodes() - before == 54


def test_a_changed_log_is_read_again(data: Data, tmp_path: Path) -> None:
    log = tmp_path / "logs" / data.val[0].name
    log.parent.mkdir()
    shutil.copy(data.val[0], log)
    cache = tmp_path / "cache"
    old = load_clips([log], cache, SIZE)
    shutil.copy(data.relabelled[0], log)  # same path, new labels
    before = image_cache.jpeg_decodes()
    new = load_clips([log], cache, SIZE)
    assert image_cache.jpeg_decodes() - before == 3 * len(new)
    assert new.cot_texts != old.cot_texts
    assert new.cot_texts == load_clips(data.relabelled[:1], tmp_path / "other", SIZE).cot_texts
    assert len(list(cache.glob("*.json"))) == 1  # the stale entry was replaced, not kept


def test_interrupted_or_damaged_cache_entries_are_rebuilt(data: Data, tmp_path: Path) -> None:
    log = data.val[0]
    good = load_clips([log], tmp_path / "reference", SIZE)
    cache = tmp_path / "cache"
    cache.mkdir()
    entry = image_cache.log_entry(cache, log, SIZE)

    def load_decodes() -> int:
        before = image_cache.jpeg_decodes()
        clips = load_clips([log], cache, SIZE)
        np.testing.assert_array_equal(clips.images, good.images)
        assert clips.data_hash == good.data_hash
        return image_cache.jpeg_decodes() - before

    # A run killed while writing: a half-written temporary file, no metadata.
    partial = entry.images_path.with_name(f".{entry.images_path.name}.999-dead.tmp")
    partial.write_bytes(entry.images_path.name.encode() * 10)
    assert load_decodes() == 27
    assert load_decodes() == 0
    # Killed between the two renames: images present, metadata missing.
    entry.meta_path.unlink()
    assert load_decodes() == 27
    # A truncated images file under a complete-looking metadata file.
    with open(entry.images_path, "r+b") as stream:
        stream.truncate(entry.images_path.stat().st_size // 2)
    assert load_decodes() == 27
    # Metadata that is not JSON, or whose columns do not fit.
    entry.meta_path.write_text('{"key": ')
    assert load_decodes() == 27
    text = entry.meta_path.read_text().replace('"clip_index": [0, 1,', '"clip_index": [1,')
    entry.meta_path.write_text(text)
    assert load_decodes() == 27
    assert load_decodes() == 0
    assert partial.exists()  # never read, never mistaken for an entry


def test_files_that_cannot_feed_the_planner_are_refused(data: Data, tmp_path: Path) -> None:
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data.val[0].read_bytes()[: data.val[0].stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"truncated\.mcap"):
        load_clips([truncated], tmp_path / "cache", SIZE)
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    with pytest.raises(DatasetError, match=r"notes\.mcap"):
        load_clips([text], tmp_path / "cache", SIZE)
    with pytest.raises(DatasetError, match=r"no /label/clip"):
        load_clips([data.unlabelled], tmp_path / "cache", SIZE)
    with pytest.raises(DatasetError, match=r"missing\.mcap"):
        load_clips([tmp_path / "missing.mcap"], tmp_path / "cache", SIZE)
    with pytest.raises(DatasetError, match="listed twice"):
        load_clips(
            [data.val[0], data.val[0].parent / ".." / "val" / data.val[0].name], tmp_path, SIZE
        )
    with pytest.raises(ValueError, match="image_size"):
        load_clips(data.val, tmp_path, (0, 64))


def test_a_clip_without_one_of_its_front_images_is_refused(data: Data, tmp_path: Path) -> None:
    source = data.val[0]
    clip_times = [t for t, _ in read_log(source)["/label/clip"]]
    dropped_at = clip_times[3]
    broken = tmp_path / "broken.mcap"
    with LogWriter(broken) as log:
        for schema, channel, message in iter_raw_messages(source):
            if channel.topic == "/camera/front_right/image" and message.log_time == dropped_at:
                continue
            log.copy_message(schema, channel, message)
    frame = f"{source.stem}-015"
    with pytest.raises(DatasetError, match=rf"broken\.mcap.*{frame}.*front_right"):
        load_clips([broken], tmp_path / "cache", SIZE)


def test_test_split_logs_load_without_futures(data: Data) -> None:
    clips = load_clips(data.test, data.root / "cache", SIZE)
    assert len(clips) == 5  # frames 0, 5, 10, 15 and the submission frame, 19
    assert not clips.has_future.any() and not clips.future.any()
    assert sequence_windows(clips, 4) == []
    (window,) = sequence_windows(clips, 8, require_future=False)
    assert list(window) == [0, 1, 2, 3, 4]


def test_sequence_windows_cover_each_clip_once(data: Data) -> None:
    clips = load_clips([*data.val, *data.test], data.root / "cache", SIZE)
    windows = sequence_windows(clips, 3)
    assert [len(w) for w in windows] == [3, 3, 3, 3, 3, 3]
    covered = np.concatenate(windows)
    assert sorted(covered) == list(np.flatnonzero(clips.has_future))
    assert len(set(covered.tolist())) == len(covered)
    for window in windows:
        assert len(set(clips.log_index[window].tolist())) == 1
        assert list(np.diff(clips.clip_index[window])) == [1] * (len(window) - 1)
    assert [len(w) for w in sequence_windows(clips, 100)] == [9, 9]  # short logs: one each
    overlapping = sequence_windows(clips, 4, stride=2)
    assert [list(clips.clip_index[w]) for w in overlapping[:3]] == [
        [0, 1, 2, 3],
        [2, 3, 4, 5],
        [4, 5, 6, 7],
    ]
    gap = clips.subset(np.array([0, 1, 2, 4, 5]))  # clip 3 missing: no window bridges it
    assert [list(gap.clip_index[w]) for w in sequence_windows(gap, 8)] == [[0, 1, 2], [4, 5]]


def test_clips_in_windows_from_an_index_query(data: Data, val_clips: ClipArrays) -> None:
    index = data.root / "index"
    build_index([data.root / "logs" / "val"], index)
    with IndexQuery(index) as engine:
        windows = engine.filter("clip_index = 6").windows()
    write_windows(data.root / "w.jsonl", windows)
    loaded = read_window_spans(data.root / "w.jsonl")
    assert len(loaded) == 2
    picked = clips_in_windows(val_clips, loaded)
    expected = [
        i
        for i in range(len(val_clips))
        for log, start, end in loaded
        if Path(log) == val_clips.log_paths[val_clips.log_index[i]].resolve()
        and start <= val_clips.time_ns[i] <= end
    ]
    assert list(picked) == sorted(set(expected)) and picked.dtype == np.int64
    assert set(np.flatnonzero(val_clips.clip_index == 6)) <= set(picked)
    # Compared by resolved path; a window on another log selects nothing.
    first = val_clips.log_paths[0]
    relative = Path(os.path.relpath(first.parent, Path.cwd())) / ".." / "val" / first.name
    t = int(val_clips.time_ns[2])
    assert list(clips_in_windows(val_clips, [(relative, t, t)])) == [2]
    assert list(clips_in_windows(val_clips, [(data.test[0], 0, 10**12)])) == []


def test_split_by_log_keeps_sequences_whole_and_is_deterministic(data: Data) -> None:
    logs = [*data.val, *data.test, *data.relabelled]
    clips = load_clips(logs, data.root / "cache", SIZE)
    train, val = split_by_log(clips, 0.3, seed=7)
    assert split_by_log(clips, 0.3, seed=7)[1].tolist() == val.tolist()
    assert sorted([*train, *val]) == list(range(len(clips))) and len(val) > 0 and len(train) > 0
    train_logs, val_logs = set(clips.log_index[train]), set(clips.log_index[val])
    assert not train_logs & val_logs

    def sequences(indices: np.ndarray) -> set[str]:
        return {clips.frame_names[i].rsplit("-", 1)[0] for i in indices}

    assert not sequences(train) & sequences(val)  # a log and its relabelled copy stay together
    shuffled = load_clips(logs[::-1], data.root / "cache", SIZE)
    _, val_shuffled = split_by_log(shuffled, 0.3, seed=7)
    assert {shuffled.log_paths[i] for i in shuffled.log_index[val_shuffled]} == {
        clips.log_paths[i] for i in clips.log_index[val]
    }
    assert len(split_by_log(clips, 0.0, seed=7)[1]) == 0
    assert len(split_by_log(clips.subset(clips.log_index == 0), 0.5, seed=7)[1]) == 0
    with pytest.raises(ValueError, match="val_fraction"):
        split_by_log(clips, 1.0, seed=7)


def test_data_hash_follows_content_not_paths(
    data: Data, tmp_path: Path, val_clips: ClipArrays
) -> None:
    moved = tmp_path / "moved"
    moved.mkdir()
    copies = [Path(shutil.copy(log, moved / log.name)) for log in data.val]
    assert load_clips(copies, tmp_path / "cache", SIZE).data_hash == val_clips.data_hash
    relabelled = load_clips(data.relabelled, data.root / "cache", SIZE)
    assert relabelled.cot_texts != val_clips.cot_texts
    assert relabelled.data_hash != val_clips.data_hash
    assert load_clips(data.val, data.root / "cache", (24, 40)).data_hash != val_clips.data_hash
    first = val_clips.subset(val_clips.log_index == 0)
    alone = load_clips(data.val[:1], data.root / "cache", SIZE)
    assert first.data_hash == alone.data_hash
    assert isinstance(first.images, np.memmap)  # contiguous: a view of the map
    np.testing.assert_array_equal(first.images, alone.images)
    picked = val_clips.subset(np.array([9, 2]))
    assert picked.frame_names == (val_clips.frame_names[2], val_clips.frame_names[9])
    assert picked.data_hash not in (val_clips.data_hash, first.data_hash)
    with pytest.raises(ValueError, match="repeat"):
        val_clips.subset(np.array([1, 1]))
