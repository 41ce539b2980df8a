"""The package layout and the one compiled part of silog; the rest is in pyproject.toml.

The folders ``planner/``, ``converters/`` and ``queries/`` sit at the top of the repository but
install as ``silog.planner``, ``silog.converters`` and ``silog.queries``, so ``pip install``
puts one name, ``silog``, in site-packages.

The replay's walk over a chunk's records, in C. It is optional: without a compiler the package
installs all the same, and silog.replay.chunk_records walks the records in Python, about a
tenth slower at max rate."""

from setuptools import Extension, find_packages, setup

# Top-level folders that install inside silog, under the same name.
MAPPED_FOLDERS = ("planner", "converters", "queries")


def _layout() -> tuple[list[str], dict[str, str]]:
    packages = find_packages(include=["silog", "silog.*"])
    package_dir = {"silog": "silog"}
    for folder in MAPPED_FOLDERS:
        name = f"silog.{folder}"
        package_dir[name] = folder
        packages += [name, *(f"{name}.{sub}" for sub in find_packages(folder))]
    return packages, package_dir


packages, package_dir = _layout()

setup(
    packages=packages,
    package_dir=package_dir,
    ext_modules=[
        Extension(
            "silog.replay._chunk_records",
            sources=["silog/replay/_chunk_records.c"],
            optional=True,
        )
    ],
)
