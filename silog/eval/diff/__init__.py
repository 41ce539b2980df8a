"""Two plan runs compared clip by clip, summarised, gated, and written as a log for viewers.

Plans are paired in one of two ways: two runs stored in the same logs (:func:`load_same_logs`),
or one run in each of two logs of the same sequence (:func:`load_log_pair`, clips matched by
frame name). Run ``a`` is the reference: every delta is ``b - a``, and a regression is ``b``
doing worse than ``a``.

One module per step: :mod:`.pairing` pairs the plans, :mod:`.metrics` compares one clip,
:mod:`.summary` summarises the clips, :mod:`.gate` is the regression gate and :mod:`.log` writes
the diff as a log; :mod:`.errors` holds the ways a comparison fails.
"""

from silog.eval.diff.errors import (
    AmbiguousRunError,
    ClipSetMismatchError,
    DiffError,
    GateSpecError,
    GateUnmeasurableError,
    NoClipsError,
    UnknownRunError,
)
from silog.eval.diff.gate import Gate, GateCheck, check_gate, parse_regression
from silog.eval.diff.log import (
    DIFF_A_PATH,
    DIFF_B_PATH,
    DIFF_CLIP,
    PLAN_DIFF_TYPE,
    DiffLogResult,
    write_diff_log,
)
from silog.eval.diff.metrics import (
    GROUPINGS,
    METRIC_LABELS,
    METRICS,
    ClipDiff,
    compare,
    load_frame_rfs,
)
from silog.eval.diff.pairing import PairedClip, load_log_pair, load_same_logs, same_sequence
from silog.eval.diff.summary import DiffSummary, GroupSummary, MetricDelta, summarize

__all__ = [
    "DIFF_A_PATH",
    "DIFF_B_PATH",
    "DIFF_CLIP",
    "GROUPINGS",
    "METRICS",
    "METRIC_LABELS",
    "PLAN_DIFF_TYPE",
    "AmbiguousRunError",
    "ClipDiff",
    "ClipSetMismatchError",
    "DiffError",
    "DiffLogResult",
    "DiffSummary",
    "Gate",
    "GateCheck",
    "GateSpecError",
    "GateUnmeasurableError",
    "GroupSummary",
    "MetricDelta",
    "NoClipsError",
    "PairedClip",
    "UnknownRunError",
    "check_gate",
    "compare",
    "load_frame_rfs",
    "load_log_pair",
    "load_same_logs",
    "parse_regression",
    "same_sequence",
    "summarize",
    "write_diff_log",
]
