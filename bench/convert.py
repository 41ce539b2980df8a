"""Conversion benchmark: `silog convert wod` on real-size synthetic shards, side by side with a
plain copy of the same shards in the same run.

    .venv/bin/python bench/convert.py [--sequences 3] [--frames 60] [--image-size 972x1079]

Prints throughput (MB/s of shard bytes) for a copy, for conversion with 1 and 2 workers, their
ratios, and peak RSS of the conversion for a split and for one twice its size.
Targets (issue 2): >= 0.5x copy throughput on one worker, near-linear scaling with --workers,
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

from silog.synth import SynthConfig, generate_wod_split  # noqa: E402

# Runs a command and reports its wall time, its JSON report and the peak RSS of the largest
# process among it and its children (the conversion's workers included).
_RUSAGE_WRAPPER = (
    "import json, resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "r = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)\n"
    "print(json.dumps({'rc': r.returncode, 'wall': time.perf_counter() - t,\n"
    "    'report': json.loads(r.stdout or 'null'),\n"
    "    'max_rss_kib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))\n"
)


def make_split(work: Path, sequences: int, frames: int, size: tuple[int, int]) -> list[Path]:
    folder = work / f"val_{sequences}x{frames}_{size[0]}x{size[1]}"
    done = folder / ".complete"
    if not done.exists():
        shutil.rmtree(folder, ignore_errors=True)
        started = time.perf_counter()
        generate_wod_split(
            SynthConfig(
                out_dir=folder,
                split="val",
                sequences=sequences,
                seed=7,
                shards=4,
                image_size=size,
                frames_per_sequence=frames,
            )
        )
        print(f"  generated {folder.name} in {time.perf_counter() - started:.1f} s", flush=True)
        done.touch()
    return sorted(folder.glob("*.tfrecord-*"))


def warm(paths: list[Path]) -> int:
    total = 0
    for path in paths:
        with open(path, "rb") as stream:
            while chunk := stream.read(1 << 24):
                total += len(chunk)
    return total


def copy_seconds(paths: list[Path], target: Path) -> float:
    target.mkdir(parents=True)
    started = time.perf_counter()
    for path in paths:
        destination = target / path.name
        shutil.copyfile(path, destination)
        with open(destination, "rb+") as stream:
            os.fsync(stream.fileno())  # the converter fsyncs each log before its rename
    return time.perf_counter() - started


def convert(paths: list[Path], out: Path, workers: int) -> dict:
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
    parser.add_argument("--sequences", type=int, default=3)
    parser.add_argument("--frames", type=int, default=150)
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
    size_bytes = warm(small)
    warm(large)
    mb = size_bytes / 1e6

    with tempfile.TemporaryDirectory(dir=args.work) as scratch:
        scratch_path = Path(scratch)
        copy_s = copy_seconds(small, scratch_path / "copy")
        one = convert(small, scratch_path / "w1", 1)
        two = convert(small, scratch_path / "w2", 2)
        big = convert(large, scratch_path / "big", 1)

    copy_rate, one_rate, two_rate = mb / copy_s, mb / one["seconds"], mb / two["seconds"]
    print(f"\nshards: {len(small)} files, {mb:.1f} MB")
    print(f"{'':28}{'MB/s':>10}{'ratio':>10}")
    print(f"{'plain copy (+fsync)':28}{copy_rate:10.1f}{1.0:10.2f}")
    print(f"{'convert, 1 worker':28}{one_rate:10.1f}{one_rate / copy_rate:10.2f}   (target >= 0.5)")
    print(f"{'convert, 2 workers':28}{two_rate:10.1f}{two_rate / copy_rate:10.2f}")
    print(
        f"scaling 1 -> 2 workers: {two_rate / one_rate:.2f}x (ideal 2.00x; {os.cpu_count()} cores, "
        "whole-process time incl. start-up)"
    )
    print(
        f"peak RSS, 1 worker: {one['max_rss_kib'] / 1024:.0f} MiB for {args.sequences} sequences, "
        f"{big['max_rss_kib'] / 1024:.0f} MiB for {2 * args.sequences} (target < 1024, flat)"
    )
    print(f"peak RSS per process, 2 workers: {two['max_rss_kib'] / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
