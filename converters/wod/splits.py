"""WOD-E2E split names and the shard file names of the released dataset."""

from __future__ import annotations

SPLITS = ("training", "val", "test")

# Prefixes of the released shards (see the format reference, section 4.4).
SHARD_STEMS = {
    "training": "training_202504031202_202504151040.tfrecord",
    "val": "val_202504211843.tfrecord",
    "test": "test_202504211836-202504220845.tfrecord",
}


def shard_name(split: str, number: int, count: int) -> str:
    return f"{SHARD_STEMS[split]}-{number:05d}-of-{count:05d}"


def split_of_shard(file_name: str) -> str:
    """The split a shard belongs to, from its file name (``val_...tfrecord-00000-of-00093``)."""
    for split in SPLITS:
        if file_name.startswith(f"{split}_") or file_name.startswith(f"{split}."):
            return split
    if file_name.startswith("validation"):
        return "val"
    return "unknown"
