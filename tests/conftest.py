"""Put the repository root and tests/ on sys.path, so that ``import core`` works from any
directory and the tests in the sub-folders (which mirror core/'s packages) find the helper
modules that sit in tests/ (checks, estimation_digest, fuzz_scenarios)."""
import sys
from pathlib import Path

for _path in (Path(__file__).resolve().parents[1], Path(__file__).resolve().parent):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))
