"""The ways two plan runs fail to compare."""


class DiffError(Exception):
    """Logs or runs that cannot be compared."""


class UnknownRunError(DiffError):
    """A run name that the logs do not hold (the message lists the runs they do)."""


class AmbiguousRunError(DiffError):
    """No run named and the log holds several."""


class NoClipsError(DiffError):
    """Nothing to compare: the logs have no labelled clips."""


class ClipSetMismatchError(DiffError):
    """The two logs of a two-log diff do not hold the same clips."""


class GateSpecError(DiffError, ValueError):
    """A ``METRIC=VALUE`` regression limit that does not parse."""


class GateUnmeasurableError(DiffError):
    """A gated metric the clips cannot measure (no logged futures, no rated frames)."""
