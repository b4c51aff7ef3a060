"""The reader fuzz harness (``benchmarks/fuzz_readers.py``), loaded once for the tests that use it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "fuzz_readers.py"


def load() -> ModuleType:
    """The harness module (imported from the benchmarks folder on first use)."""
    if "fuzz_readers" not in sys.modules:
        spec = importlib.util.spec_from_file_location("fuzz_readers", _PATH)
        assert spec is not None
        assert spec.loader is not None
        sys.modules["fuzz_readers"] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules["fuzz_readers"])
    return sys.modules["fuzz_readers"]
