"""Start-up benchmark: a whole `silog query` process side by side with a bare Python process that
opens the same `index.duckdb` read-only and runs the same SELECT, the same two in-process, and
the wall time of `silog --help` and of every command's `--help`, all in one run.

    .venv/bin/python bench/startup.py [--runs 7] [--json bench_out/startup.json]

The index is the demo's (scripts/demo.sh: 4 synthetic validation sequences, seed 0, 2 shards,
ground-truth labels imported), built once under --work. The query is the demo's question
`silog query "intent='yielding'"` in its default table view; the bare process runs the SELECT
that view amounts to (the table's columns, ordered by log and anchor time) and prints the rows.
Whole-process figures are medians of --runs runs, silog and its baseline alternated so that
load on the machine hits both alike; each also reports how many modules it imported
(`-X importtime`) and which of the heavy packages were among them. In-process figures are
medians of 50 calls after a warm-up: `IndexQuery` open + filter + close against
`duckdb.connect` + execute + close.
Targets (the speed issue): the query process <= 1.5x the bare DuckDB process; `silog --help` and
every command's `--help` <= 0.25 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import click  # noqa: E402
import duckdb  # noqa: E402
from _cache import cached_folder  # noqa: E402

from silog.annotate.choice import AnnotatorChoice  # noqa: E402
from silog.cli import main as silog_main  # noqa: E402
from silog.cli.index import CLIP_TABLE_COLUMNS, TABLE_ROWS  # noqa: E402
from silog.converters.wod.convert import ConvertOptions, convert_wod  # noqa: E402
from silog.queries.build import build_index  # noqa: E402
from silog.queries.database import DATABASE  # noqa: E402
from silog.queries.engine import IndexQuery  # noqa: E402
from silog.synth import SynthConfig, generate_wod_split  # noqa: E402

QUERY_RATIO_TARGET = 1.5
HELP_TARGET_S = 0.25
IN_PROCESS_CALLS = 50
HEAVY = ("torch", "pyarrow", "matplotlib", "transformers", "numpy", "zenoh", "duckdb")

EXPRESSION = "intent = 'yielding'"
SELECT = (
    f"SELECT {', '.join(CLIP_TABLE_COLUMNS)} FROM clips WHERE {EXPRESSION} "
    f"ORDER BY log, t_anchor LIMIT {TABLE_ROWS + 1}"
)
# What a user would run instead of `silog query`: open the index read-only, SELECT, print.
BARE = (
    "import sys, duckdb\n"
    "con = duckdb.connect(sys.argv[1], read_only=True)\n"
    "for row in con.execute(sys.argv[2]).fetchall():\n"
    "    print(*row, sep='\\t')\n"
    "con.close()\n"
)
SILOG = [sys.executable, "-m", "silog"]


def demo_index(work: Path) -> Path:
    def build(folder: Path) -> str:
        shards = folder / "wod"
        generate_wod_split(SynthConfig(out_dir=shards, split="val", sequences=4, seed=0, shards=2))
        labels = AnnotatorChoice("import", shards / "val_silog_ground_truth.jsonl")
        convert_wod([shards], ConvertOptions(out_dir=folder / "logs", annotator=labels))
        report = build_index([folder / "logs"], folder / "index")
        return f"{report.clips} clips"

    return cached_folder(work / "demo_index_seed0", build) / "index"


def wall_s(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True, cwd=ROOT)
    return time.perf_counter() - started


def imports(command: list[str]) -> tuple[int, list[str]]:
    """(modules the process imported, the heavy packages among them), from -X importtime."""
    result = subprocess.run(
        [command[0], "-X", "importtime", *command[1:]], capture_output=True, text=True, cwd=ROOT
    )
    names = [
        line.rsplit("|", 1)[1].strip()
        for line in result.stderr.splitlines()
        if line.startswith("import time:") and not line.rstrip().endswith("package")
    ]
    return len(names), sorted({n.split(".")[0] for n in names} & set(HEAVY))


def alternated(commands: dict[str, list[str]], runs: int) -> dict[str, float]:
    """Median wall time of each command, the commands taking turns run by run."""
    times: dict[str, list[float]] = {name: [] for name in commands}
    for command in commands.values():  # warm the page cache and .pyc files
        wall_s(command)
    for _ in range(runs):
        for name, command in commands.items():
            times[name].append(wall_s(command))
    return {name: statistics.median(values) for name, values in times.items()}


def in_process(index: Path) -> dict[str, float]:
    """Median seconds of one query in this process: silog's engine, and bare DuckDB."""

    def engine() -> object:
        with IndexQuery(index) as query:
            return query.filter(EXPRESSION, columns=list(CLIP_TABLE_COLUMNS), limit=TABLE_ROWS + 1)

    def bare() -> object:
        con = duckdb.connect(str(index / DATABASE), read_only=True)
        rows = con.execute(SELECT).fetchall()
        con.close()
        return rows

    medians = {}
    for name, call in (("silog", engine), ("bare", bare)):
        call()
        times = []
        for _ in range(IN_PROCESS_CALLS):
            started = time.perf_counter()
            call()
            times.append(time.perf_counter() - started)
        medians[name] = statistics.median(times)
    return medians


def help_commands() -> list[list[str]]:
    """`--help` and every command's, groups' subcommands included."""
    paths: list[list[str]] = [[]]
    context = click.Context(silog_main)
    for name in silog_main.list_commands(context):
        command = silog_main.get_command(context, name)
        paths.append([name])
        if isinstance(command, click.Group):
            paths += [[name, sub] for sub in command.list_commands(context)]
    return [[*path, "--help"] for path in paths]


def verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=7, help="whole-process runs per command")
    parser.add_argument("--work", type=Path, default=ROOT / "bench_out" / "startup")
    parser.add_argument("--json", type=Path, help="Also write every figure to this file.")
    args = parser.parse_args()
    index = demo_index(args.work)
    query_args = ["query", EXPRESSION, "--index", str(index)]
    processes = {
        "python -c pass (interpreter start)": [sys.executable, "-c", "pass"],
        "bare DuckDB process": [sys.executable, "-c", BARE, str(index / DATABASE), SELECT],
        f'silog query "{EXPRESSION}"': [*SILOG, *query_args],
    }
    medians = alternated(processes, args.runs)
    python_s, bare_s, silog_s = medians.values()
    print(f"1. whole process, median of {args.runs} alternated runs, duckdb {duckdb.__version__}")
    print(f"{'':44}{'ms':>8}{'vs bare':>9}{'modules':>9}  heavy packages")
    figures: dict = {"process": {}, "help": {}}
    for label, command in processes.items():
        modules, heavy = imports(command)
        print(
            f"{label:44}{medians[label] * 1e3:8.0f}{medians[label] / bare_s:8.2f}x"
            f"{modules:9d}  {', '.join(heavy) or '-'}"
        )
        figures["process"][label] = {"s": medians[label], "modules": modules, "heavy": heavy}
    ratio = silog_s / bare_s
    print(
        f"silog query costs {(silog_s - bare_s) * 1e3:.0f} ms more than the bare process; "
        f"both start an interpreter ({python_s * 1e3:.0f} ms)"
    )

    calls = in_process(index)
    print(f"\n2. in process, median of {IN_PROCESS_CALLS} calls (open, query, close)")
    for name, seconds in calls.items():
        print(f"{name:44}{seconds * 1e3:8.2f}{seconds / calls['bare']:8.2f}x")
    figures["in_process"] = calls

    helps = help_commands()
    help_medians = alternated({" ".join(["silog", *h]): [*SILOG, *h] for h in helps}, args.runs)
    print(f"\n3. --help, median of {args.runs} runs each")
    print(f"{'':44}{'ms':>8}{'modules':>9}  heavy packages")
    for (label, seconds), command in zip(help_medians.items(), helps, strict=True):
        modules, heavy = imports([*SILOG, *command])
        print(f"{label:44}{seconds * 1e3:8.0f}{modules:9d}  {', '.join(heavy) or '-'}")
        figures["help"][label] = {"s": seconds, "modules": modules, "heavy": heavy}
    slowest_label, slowest = max(help_medians.items(), key=lambda item: item[1])

    summary = [
        (
            f"query process <= {QUERY_RATIO_TARGET}x bare DuckDB",
            f"{ratio:.2f}x",
            verdict(ratio <= QUERY_RATIO_TARGET),
        ),
        (
            f"every --help <= {HELP_TARGET_S} s",
            f"slowest {slowest * 1e3:.0f} ms ({slowest_label})",
            verdict(slowest <= HELP_TARGET_S),
        ),
    ]
    print("\nsummary")
    for label, value, result in summary:
        print(f"  {label:36}{value:>44}  {result}")
    figures["summary"] = {
        "query_ratio": ratio,
        "query_ratio_target": QUERY_RATIO_TARGET,
        "slowest_help_s": slowest,
        "help_target_s": HELP_TARGET_S,
        "met": all(result == "met" for *_, result in summary),
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
