"""``silog convert rosbag``: one ROS 1 or ROS 2 bag -> one silog log (docs/ROSBAG.md).

The log has the schema the WOD-E2E converter writes (docs/SCHEMA.md), so every silog tool reads
it: frames are sampled on a fixed grid (default 10 Hz) clocked by one camera, and every frame's
ego state, past and future are derived from the bag's odometry or pose stream at exact 0.25 s
steps, in that frame's ``base_link``.

Two passes over the bag keep memory bounded: the first reads the ego motion, the camera message
times, camera infos, the route and ``/tf_static``; the second reads the images (and ``/tf``) and
writes each frame as soon as its images are in. Bad input raises a
:class:`~silog.converters.rosbag.errors.BagImportError` that names the bag, topic and time; the log
appears under its final name only when complete.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from silog import __version__
from silog.converters.rosbag.bag_reader import BagContext, bag_paths, open_bag
from silog.converters.rosbag.bag_scan import BagScan, scan_bag
from silog.converters.rosbag.ego_track import EgoTrack
from silog.converters.rosbag.frame_grid import FramePlan, plan_frames
from silog.converters.rosbag.import_report import ImportProgress, ImportReport
from silog.converters.rosbag.log_builder import LogBuilder
from silog.converters.rosbag.mapping import BagMapping, sanitized_sequence_id
from silog.converters.rosbag.topic_roles import mapped_connections
from silog.logformat.log_writer import LogWriter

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
        target.parent.mkdir(parents=True, exist_ok=True)
        progress.pass_started("write log", total)
        with LogWriter(target, compression=options.compression) as log:
            builder = LogBuilder(
                log, context, scan, track, plan, sequence_id, options.annotator, report
            )
            builder.run(connections, progress)
            metadata = _metadata(options, bag, bag_format, sequence_id, scan, track, plan, builder)
            for name, data in metadata.items():
                log.add_metadata(name, data)
    if builder.labels is not None:
        report.clips = builder.labels.clip_count
        report.label_counts = dict(builder.labels.counts)
    report.log = str(target)
    report.output_bytes = target.stat().st_size
    report.seconds = time.monotonic() - started
    return report


def _metadata(
    options: ImportOptions,
    bag: Path,
    bag_format: str,
    sequence_id: str,
    scan: BagScan,
    track: EgoTrack,
    plan: FramePlan,
    builder: LogBuilder,
) -> dict[str, dict[str, str]]:
    mapping = options.mapping
    metadata = {
        "silog": {
            "silog_version": __version__,
            "log_format": "silog/1",
            "converter": CONVERTER,
            "sequence_id": sequence_id,
            "source_bag": Path(bag).name,
            "frame_count": str(builder.report.frames),
            "first_frame_index": str(builder.first_index),
            "last_frame_index": str(builder.last_index),
            "rated_frames": "0",
            "odometry_breaks": str(len(track.gaps())),
            "cameras": ",".join(c.name for c in mapping.cameras),
        },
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
            "ego_frame": builder.renamer.ego,
        },
    }
    if builder.labels is not None:
        metadata["annotation"] = builder.labels.metadata()
    return metadata
