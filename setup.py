"""The one compiled part of silog; everything else about the package is in pyproject.toml.

The replay's walk over a chunk's records, in C. It is optional: without a compiler the package
installs all the same, and silog.replay.chunk_records walks the records in Python, about a
tenth slower at max rate."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "silog.replay._chunk_records",
            sources=["silog/replay/_chunk_records.c"],
            optional=True,
        )
    ]
)
