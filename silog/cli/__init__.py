"""The ``silog`` command line, one module per command family, each imported only when one of
its commands runs or shows its help (silog/cli/commands.py lists them).

Exit codes: 0 success, 1 failure, 2 usage error, 3 finished but some input records were
skipped (details in the report), 4 a regression gate failed (silog diff --tolerance);
silog query: 1 no clip matched, 2 a bad expression, bad SQL or no index.
"""

from silog.cli.common import main

__all__ = ["main"]
