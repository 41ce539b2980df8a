"""Conversion benchmark: `silog convert wod` on real-size synthetic shards, side by side with a
plain copy of the same shards in the same run.

    .venv/bin/python bench/convert.py [--sequences 4] [--frames 100] [--image-size 972x1079]

Prints throughput (MB/s of shard bytes) for a copy, for conversion with 1 and 2 workers, their
ratios, and peak RSS of the conversion for a split and for one twice its size.
Targets: >= 0.5x copy throughput on one worker, near-linear scaling with --workers,
peak RSS under 1 GiB and independent of the split's size.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from _cache import cached_folder  # noqa: E402

from silog.synth import SynthConfig, generate_wod_split  # noqa: E402

# Runs a command and reports its wall time, its JSON report and the peak RSS of the largest
# process among it and its children (the conversion's workers included).
# Camera noise that makes the synthetic JPEGs as large as real WOD-E2E frames (~330 KB front):
# clean renders compress several times better, which would make MB/s meaningless.
SENSOR_NOISE = 12.0

_RUSAGE_WRAPPER = (
    "import json, resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "r = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)\n"
    "print(json.dumps({'rc': r.returncode, 'wall': time.perf_counter() - t,\n"
    "    'report': json.loads(r.stdout or 'null'),\n"
    "    'max_rss_kib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))\n"
)


def make_split(work: Path, sequences: int, frames: int, size: tuple[int, int]) -> list[Path]:
    def build(folder: Path) -> None:
        generate_wod_split(
            SynthConfig(
                out_dir=folder,
                split="val",
                sequences=sequences,
                seed=7,
                shards=4,
                image_size=size,
                frames_per_sequence=frames,
                sensor_noise=SENSOR_NOISE,
            )
        )

    name = f"val_{sequences}x{frames}_{size[0]}x{size[1]}_noise{SENSOR_NOISE:g}"
    return sorted(cached_folder(work / name, build).glob("*.tfrecord-*"))


def warm(paths: list[Path]) -> int:
    total = 0
    for path in paths:
        with open(path, "rb") as stream:
            while chunk := stream.read(1 << 24):
                total += len(chunk)
    return total


def copy_seconds(paths: list[Path], target: Path, *, kernel: bool) -> float:
    """A plain copy, fsynced like the converter's logs: through user space (read + write, what
    any program that transforms the bytes must at least do) or by the kernel (copy_file_range,
    which on some filesystems shares blocks instead of moving them)."""
    target.mkdir(parents=True)
    started = time.perf_counter()
    for path in paths:
        destination = target / path.name
        if kernel:
            shutil.copyfile(path, destination)
        else:
            with open(path, "rb") as source, open(destination, "wb") as sink:
                while block := source.read(4 << 20):
                    sink.write(block)
        with open(destination, "rb+") as stream:
            os.fsync(stream.fileno())
    return time.perf_counter() - started


def convert(paths: list[Path], out: Path, workers: int, *extra: str) -> dict:
    command = [
        sys.executable,
        "-m",
        "silog",
        "convert",
        "wod",
        *map(str, paths),
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--json",
        *extra,
    ]
    result = json.loads(
        subprocess.run(
            [sys.executable, "-c", _RUSAGE_WRAPPER, *command],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    )
    if result["rc"] != 0 or result["report"] is None:
        raise SystemExit(f"conversion failed: {result}")
    result["seconds"] = result["report"]["seconds"]  # the conversion itself, without start-up
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequences", type=int, default=4)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--image-size", default="972x1079")
    parser.add_argument("--work", type=Path, default=ROOT / "bench_out" / "convert")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.image_size.split("x"))

    print(
        f"data: {args.sequences} and {2 * args.sequences} sequences x {args.frames} frames, "
        f"front camera {size[0]}x{size[1]}"
    )
    small = make_split(args.work, args.sequences, args.frames, size)
    large = make_split(args.work, 2 * args.sequences, args.frames, size)
    small_mb, large_mb = warm(small) / 1e6, warm(large) / 1e6

    with tempfile.TemporaryDirectory(dir=args.work) as scratch:
        scratch_path = Path(scratch)
        copy_s = copy_seconds(large, scratch_path / "copy", kernel=False)
        kernel_copy_s = copy_seconds(large, scratch_path / "kernel_copy", kernel=True)
        one = convert(large, scratch_path / "w1", 1)
        two = convert(large, scratch_path / "w2", 2)
        lz4 = convert(large, scratch_path / "lz4", 1, "--compression", "lz4")
        raw = convert(large, scratch_path / "raw", 1, "--annotator", "none")
        small_one = convert(small, scratch_path / "small", 1)

    copy_rate = large_mb / copy_s
    frames = one["report"]["frames"]
    print(f"\nshards of the larger split: {len(large)} files, {large_mb:.1f} MB, {frames} frames")
    print(f"{'':44}{'MB/s':>8}{'frames/s':>10}{'ratio':>8}")
    rows = [
        ("plain copy, read + write (+fsync)", copy_s),
        ("kernel copy, shutil.copyfile (+fsync)", kernel_copy_s),
        ("convert, 1 worker (defaults: no compression)", one["seconds"]),
        ("convert, 2 workers", two["seconds"]),
        ("convert, 1 worker, LZ4 chunks", lz4["seconds"]),
        ("convert, 1 worker, no labels", raw["seconds"]),
    ]
    for label, seconds in rows:
        rate = large_mb / seconds
        print(f"{label:44}{rate:8.1f}{frames / seconds:10.0f}{rate / copy_rate:8.2f}")
    print("(ratios against the read + write copy; target: convert >= 0.5x on one worker)")
    print(
        f"scaling 1 -> 2 workers: {one['seconds'] / two['seconds']:.2f}x "
        f"(ideal 2.00x on {os.cpu_count()} cores)"
    )
    print(
        f"peak RSS (largest process), 1 worker: {small_one['max_rss_kib'] / 1024:.0f} MiB for "
        f"{args.sequences} sequences ({small_mb:.0f} MB), {one['max_rss_kib'] / 1024:.0f} MiB for "
        f"{2 * args.sequences} ({large_mb:.0f} MB); 2 workers: "
        f"{two['max_rss_kib'] / 1024:.0f} MiB (target < 1024, independent of the split's size)"
    )


if __name__ == "__main__":
    main()
