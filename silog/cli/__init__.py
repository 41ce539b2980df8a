"""The ``silog`` command line, one module per command family.

Exit codes: 0 success, 1 failure, 2 usage error, 3 finished but some input records were
skipped (details in the report).
"""

from silog.cli import annotate, convert, index, info, planner, replay, synth  # noqa: F401 - registers
from silog.cli.common import main

__all__ = ["main"]
