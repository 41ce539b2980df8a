"""Writes a sequence's ``/label/clip`` messages: clips are collected as the frames go by and
labelled together at the end, so an annotator that batches (concurrent VLM requests) can."""

from __future__ import annotations

from collections import Counter

from silog.annotate.label import Annotator, label_clips
from silog.annotate.message import clip_label_message
from silog.logformat import topics
from silog.logformat.clips import ClipInput, ClipSequencer
from silog.logformat.log_writer import LogWriter
from silog.logformat.trajectory import TrajectoryStates


class ClipLabelWriter:
    def __init__(self, log: LogWriter, annotator: Annotator) -> None:
        self.log = log
        self.annotator = annotator
        self.counts: Counter[str] = Counter()
        self.fallbacks = 0  # clips labelled by the annotator's rules fallback instead of itself
        self._sequencer = ClipSequencer()
        self._pending: list[tuple[int, ClipInput]] = []

    def add_clip(
        self,
        t: int,
        sequence_id: str,
        frame_name: str,
        frame_index: int,
        route_command: str,
        past: TrajectoryStates,
        future: TrajectoryStates,
        front_images: dict[str, bytes],
    ) -> None:
        images = front_images if self.annotator.needs_images else {}
        clip = self._sequencer.next_clip(
            sequence_id, frame_name, frame_index, route_command, past, future, images
        )
        self._pending.append((t, clip))

    def finish(self) -> None:
        """Label every collected clip and write the labels at their clips' times."""
        labels = label_clips([clip for _, clip in self._pending], self.annotator)
        for (t, _), label in zip(self._pending, labels, strict=True):
            self.log.write(
                topics.LABEL_CLIP, topics.TYPES[topics.LABEL_CLIP], t, clip_label_message(label, t)
            )
            self.counts[f"intent:{label.intent or 'none'}"] += 1
            if label.actions is not None:
                self.counts[f"lon:{label.actions.longitudinal}"] += 1
                self.counts[f"lat:{label.actions.lateral}"] += 1
            if label.validator_overrode:
                self.counts["validator_overrode"] += 1
            if label.annotator != self.annotator.name:
                self.fallbacks += 1
        self._pending.clear()

    @property
    def clip_count(self) -> int:
        return sum(v for k, v in self.counts.items() if k.startswith("intent:"))

    def metadata(self) -> dict[str, str]:
        return {
            "annotator": self.annotator.name,
            "annotator_version": self.annotator.version,
            "clips": str(self.clip_count),
            "validator_overrides": str(self.counts.get("validator_overrode", 0)),
        }
