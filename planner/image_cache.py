"""The planner's on-disk cache: camera images decoded once, downscaled, memory-mapped.

One entry per log and image size: ``<name>.npy`` (uint8 images, clips x cameras x H x W x 3)
and ``<name>.json`` (the key that says which log file it was made from, plus the caller's
per-clip metadata). Both are written to a temporary name and renamed into place, images first
and metadata last, so an entry whose metadata is present and whose key matches is complete;
anything else (a leftover temporary file, a truncated array, a key from an older log) is
rebuilt, never trusted.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import PIL
from PIL import Image

# Bump when the decode, the resize or the metadata layout changes: old entries then stop
# matching and are rebuilt.
CACHE_VERSION = 2
_SETS_DIR = "sets"
_SETS_KEPT = 4  # concatenated arrays kept per image size (e.g. train, val, a query or two)

_decodes = 0


class ImageDecodeError(ValueError):
    """Bytes that Pillow cannot decode as an image."""


def jpeg_decodes() -> int:
    """How many images this process has decoded so far (tests use it to prove a cache hit)."""
    return _decodes


def decode_image(data: bytes, image_size: tuple[int, int]) -> np.ndarray:
    """A JPEG (or any Pillow image) as uint8 RGB of ``image_size`` = (height, width).

    ``draft`` lets libjpeg decode straight at 1/2 .. 1/8 scale (never below the target), which
    is most of the saving on real 972 x 1079 frames; the bilinear resize then filters over the
    whole source footprint, so the downscale is antialiased. The aspect ratio is kept: a source
    of another aspect is cropped about its centre to the target's, so shapes (a pedestrian, a
    light head) are not squashed.
    """
    global _decodes
    height, width = image_size
    try:
        with Image.open(io.BytesIO(data)) as image:
            image.draft("RGB", (width, height))
            rgb = image.convert("RGB")
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as exc:
        raise ImageDecodeError(f"cannot decode the image: {exc}") from exc
    _decodes += 1
    if rgb.size != (width, height):
        rgb = rgb.resize(
            (width, height), Image.Resampling.BILINEAR, box=aspect_crop(rgb.size, image_size)
        )
    return np.asarray(rgb, dtype=np.uint8)


def aspect_crop(source: tuple[int, int], image_size: tuple[int, int]) -> tuple[int, int, int, int]:
    """The centred (left, top, right, bottom) box of a ``source`` (width, height) image that has
    the aspect of ``image_size`` = (height, width)."""
    source_width, source_height = source
    height, width = image_size
    if source_width * height > width * source_height:  # source wider: crop the sides
        kept = source_height * width / height
        left = (source_width - kept) / 2
        return round(left), 0, round(left + kept), source_height
    kept = source_width * height / width
    top = (source_height - kept) / 2
    return 0, round(top), source_width, round(top + kept)


@dataclass(frozen=True)
class CacheEntry:
    images_path: Path
    meta_path: Path
    key: dict[str, Any]


def log_entry(cache_dir: Path, log: Path, image_size: tuple[int, int]) -> CacheEntry:
    """Where the cache of ``log`` at ``image_size`` lives, and the key its contents must carry.

    The file name depends on the log's absolute path only, so a rewritten log replaces its old
    entry instead of leaving it behind; size and mtime go into the key inside.
    """
    absolute = log.resolve()
    stat = absolute.stat()
    height, width = image_size
    key = {
        "version": CACHE_VERSION,
        "log": str(absolute),
        "size": stat.st_size,
        "mtime_ns": stat.st_mtime_ns,
        "image_size": [height, width],
        "pillow": PIL.__version__,  # its libjpeg decides the decoded pixels
    }
    path_hash = hashlib.sha256(str(absolute).encode()).hexdigest()[:16]
    name = f"{absolute.stem}-{path_hash}-{height}x{width}-v{CACHE_VERSION}"
    return CacheEntry(cache_dir / f"{name}.npy", cache_dir / f"{name}.json", key)


def read_entry(entry: CacheEntry) -> tuple[np.memmap, dict[str, Any]] | None:
    """The images (read-only memmap) and metadata of a complete entry with a matching key;
    None when the entry is missing, stale or damaged."""
    try:
        meta = json.loads(entry.meta_path.read_text())
        if not isinstance(meta, dict) or meta.get("key") != entry.key:
            return None
        clips = meta["clips"]
        size = tuple(entry.key["image_size"])
        images = np.load(entry.images_path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if images.dtype != np.uint8 or images.shape[0] != clips or images.shape[2:] != (*size, 3):
        return None
    return images, meta


def write_entry(entry: CacheEntry, images: np.ndarray, meta: dict[str, Any]) -> None:
    """Images first, metadata (the commit mark) last, each by rename."""
    entry.images_path.parent.mkdir(parents=True, exist_ok=True)
    _write_atomically(entry.images_path, lambda f: np.save(f, images, allow_pickle=False))
    text = json.dumps({"key": entry.key, "clips": len(images), **meta})
    _write_atomically(entry.meta_path, lambda f: f.write(text.encode()))


def concatenated(
    cache_dir: Path, parts: list[tuple[dict[str, Any], np.ndarray]], image_size: tuple[int, int]
) -> np.memmap:
    """The images of several entries as one read-only memmap, so a training set of any size
    stays on disk; made once per distinct list of entry keys by copying the entries' arrays
    (no decoding), and kept for the next run."""
    height, width = image_size
    digest = hashlib.sha256(json.dumps([key for key, _ in parts]).encode()).hexdigest()[:24]
    directory = cache_dir / _SETS_DIR
    path = directory / f"{digest}-{height}x{width}-v{CACHE_VERSION}.npy"
    total = sum(len(images) for _, images in parts)
    shape = (total, *parts[0][1].shape[1:])
    try:
        found = np.load(path, mmap_mode="r", allow_pickle=False)
        if found.dtype == np.uint8 and found.shape == shape:
            os.utime(path)  # recency for the pruning below
            return found
    except (OSError, ValueError):
        pass
    directory.mkdir(parents=True, exist_ok=True)
    temporary = _temporary_name(path)
    try:
        out = np.lib.format.open_memmap(temporary, mode="w+", dtype=np.uint8, shape=shape)
        start = 0
        for _, images in parts:
            out[start : start + len(images)] = images
            start += len(images)
        out.flush()
        del out
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    _prune_sets(directory, f"-{height}x{width}-v{CACHE_VERSION}.npy", keep=path)
    return np.load(path, mmap_mode="r", allow_pickle=False)


def _prune_sets(directory: Path, suffix: str, keep: Path) -> None:
    """Each concatenation duplicates its entries' bytes, so only the most recently used few
    are kept. A process still mapping a removed file keeps reading it (POSIX unlink)."""
    recency: list[tuple[int, Path]] = []
    for candidate in directory.glob(f"*{suffix}"):
        try:
            if candidate != keep:
                recency.append((candidate.stat().st_mtime_ns, candidate))
        except FileNotFoundError:
            continue  # another process pruned it first
    for _, old in sorted(recency, reverse=True)[_SETS_KEPT - 1 :]:
        old.unlink(missing_ok=True)


def _temporary_name(path: Path) -> Path:
    # Unique per writer: two processes filling the same entry never share a temporary file.
    return path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")


def _write_atomically(path: Path, write: Callable[[BinaryIO], object]) -> None:
    temporary = _temporary_name(path)
    try:
        with open(temporary, "wb") as stream:
            write(stream)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
