"""Reading MCAP logs: every file the specification allows, damaged ones as located errors.

``silog.log_reader`` is the interface the commands use; this package holds its parts: the
record parsers (``records``), the indexed fast path through the summary section
(``indexed``), the streamed scan of the data section for files without a usable summary
(``scan``), the layout both produce (``layout``) and the ordered message walk over it
(``messages``).
"""
