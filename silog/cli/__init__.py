"""The ``silog`` command line, one module per command family.

Exit codes: 0 success, 1 failure, 2 usage error, 3 finished but some input records were
skipped (details in the report), 4 a regression gate failed (silog diff --tolerance);
silog query: 1 no clip matched, 2 a bad expression, bad SQL or no index.
"""

from silog.cli import (  # noqa: F401 - importing registers the commands
    annotate,
    convert,
    diff,
    evaluate,
    export,
    index,
    info,
    planner,
    replay,
    synth,
)
from silog.cli.common import main

__all__ = ["main"]
