"""The scripts of benchmarks/ as modules, for the tests of their functions (benchmarks/ is not a package)."""

import importlib.util
from pathlib import Path


def load_benchmark(name: str):
    """The module of the script ``benchmarks/<name>.py``."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).parents[1] / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
