"""``silog convert rosbag``: one ROS 1 or ROS 2 bag -> one silog log (docs/ROSBAG.md).

The log has the schema the WOD-E2E converter writes (docs/SCHEMA.md), so every silog tool reads
it: frames are sampled on a fixed grid (default 10 Hz) clocked by one camera, and every frame's
ego state, past and future are derived from the bag's odometry or pose stream at exact 0.25 s
steps, in that frame's ``base_link``.

Two passes over the bag keep memory bounded: the first reads the ego motion, the camera message
times, camera infos, the route and ``/tf_static``; the second reads the images (and ``/tf``) and
gives out each frame as soon as its images are in, written through the adapter interface
(:func:`~silog.converters.interface.write_sequence`). Bad input raises a
:class:`~silog.converters.rosbag.errors.BagImportError` that names the bag, topic and time; the log
appears under its final name only when complete.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from silog.annotate.choice import AnnotatorChoice
from silog.converters.interface import SequenceMetadata, write_sequence
from silog.converters.rosbag.bag_reader import BagContext, bag_paths, open_bag
from silog.converters.rosbag.bag_scan import BagScan, scan_bag
from silog.converters.rosbag.bag_sequence import BagSequence
from silog.converters.rosbag.ego_track import EgoTrack
from silog.converters.rosbag.frame_grid import FramePlan, plan_frames
from silog.converters.rosbag.import_report import ImportProgress, ImportReport
from silog.converters.rosbag.mapping import BagMapping, sanitized_sequence_id
from silog.converters.rosbag.ros_messages import TfRenamer
from silog.converters.rosbag.topic_roles import mapped_connections
from silog.logformat import topics

CONVERTER = "converters.rosbag"


@dataclass(frozen=True)
class ImportOptions:
    out: Path  # the log file, or an existing directory for <sequence id>.mcap
    mapping: BagMapping
    mapping_path: Path | None = None
    annotator: str = "rules"  # rules | none (and whatever AnnotatorChoice accepts)
    compression: str = "none"
    # ``--out newdir/``: a folder even though it does not exist yet (created when the log is
    # written, so a failed import leaves nothing behind).
    out_is_dir: bool = False


def import_bag(
    bag: Path, options: ImportOptions, progress: ImportProgress | None = None
) -> ImportReport:
    """Convert ``bag`` into one silog log; see the module docstring."""
    progress = progress or ImportProgress()
    started = time.monotonic()
    paths, bag_format = bag_paths(Path(bag))
    label = str(bag)
    mapping = options.mapping
    sequence_id = mapping.sequence_id or sanitized_sequence_id(
        Path(bag).stem if Path(bag).is_file() else Path(bag).resolve().name
    )
    as_folder = options.out_is_dir or options.out.is_dir()
    target = options.out / f"{sequence_id}.mcap" if as_folder else options.out
    report = ImportReport(bag=str(bag), bag_format=bag_format, sequence_id=sequence_id)
    annotator = AnnotatorChoice(options.annotator).for_sequence(sequence_id)
    with open_bag(paths, label) as reader:
        context = BagContext(reader, mapping, label)
        connections = mapped_connections(reader, mapping, label)
        total = sum(c.msgcount for c in connections)
        progress.pass_started("scan bag", total)
        scan = scan_bag(context, connections, progress)
        track = EgoTrack(
            np.array(scan.ego_t, dtype=np.int64),
            np.array(scan.ego_xyz, dtype=np.float64),
            np.array(scan.ego_yaw, dtype=np.float64),
        )
        plan = plan_frames(mapping, scan, track, label, sequence_id)
        report.frames_without_past = plan.without_past
        report.issues.extend(plan.issues)
        renamer = TfRenamer(
            scan.world_frame, mapping.ego_frame or scan.ego_child_frame or topics.BASE_FRAME
        )
        described = _metadata(options, bag, bag_format, scan, track, plan, renamer)
        target.parent.mkdir(parents=True, exist_ok=True)
        progress.pass_started("write log", total)
        sequence = BagSequence(
            context, scan, track, plan, renamer, connections, progress, report, described
        )
        written = write_sequence(
            sequence, target, annotator=annotator, compression=options.compression
        )
    assert written is not None  # plan_frames raises for a bag without a frame to write
    report.frames = written.frames
    report.frames_with_future = written.frames_with_future
    report.images = written.images
    report.clips = written.clips
    report.label_counts = written.label_counts
    report.log = str(target)
    report.output_bytes = target.stat().st_size
    report.seconds = time.monotonic() - started
    return report


def _metadata(
    options: ImportOptions,
    bag: Path,
    bag_format: str,
    scan: BagScan,
    track: EgoTrack,
    plan: FramePlan,
    renamer: TfRenamer,
) -> SequenceMetadata:
    """What the log's metadata says of the bag: the writer adds its counts to the ``silog``
    record, and the ``rosbag`` record holds the mapping."""
    mapping = options.mapping
    return SequenceMetadata(
        converter=CONVERTER,
        source={"source_bag": Path(bag).name},
        cameras=[c.name for c in mapping.cameras],
        odometry_breaks=len(track.gaps()),
        records={
            "rosbag": {
                "source_bag": str(Path(bag).resolve()),
                "bag_format": bag_format,
                "mapping": mapping.to_json(),
                "mapping_file": str(options.mapping_path) if options.mapping_path else "",
                "frame_rate_hz": repr(mapping.frame_rate_hz),
                "clock_camera": mapping.clock_camera,
                "stamps": mapping.stamps,
                "start_time_ns": str(plan.start_ns),
                "ego_topic": mapping.ego_topic,
                "ego_type": mapping.ego_type,
                "world_frame": scan.world_frame,
                "ego_frame": renamer.ego,
            }
        },
    )
