"""Shared test set-up: ``scripts/`` holds the in-process compositions (offline loop, study).

Helper modules the tests share (``_helpers_rerun.py``) get pytest's assertion rewriting,
so that their asserts report the values as a test's own do.
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
pytest.register_assert_rewrite("_helpers_rerun")
