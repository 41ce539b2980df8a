"""Synthetic WOD-E2E: procedural driving scenes written as shards in the released format.

The public entry point is :func:`generate_wod_split`; ``silog synth wod`` calls it.
"""

from silog.synth.generate import SynthConfig, SynthSummary, generate_wod_split

__all__ = ["SynthConfig", "SynthSummary", "generate_wod_split"]
