"""``scripts/bench.py --quick --json OUT``: every row present, with the schema.

Behaviour only: no assertion on any measured time or rate (the machine is
shared and noisy). rotorpy is optional: without it, the comparison rows are
present, carry our value and are marked skipped with the install hint. SITL
rows may be skipped on a machine where the two processes cannot fly; they
are still present and say why.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from geopid.lab.bench.core import ROTORPY_MISSING, ROW_KEYS
from geopid.lab.bench.names import all_expected

ROOT = Path(__file__).resolve().parents[3]
BENCH = ROOT / "scripts" / "bench.py"


pytestmark = [pytest.mark.slow, pytest.mark.sitl]


def _have(mod: str) -> bool:
    try:
        __import__(mod)
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], dict, str]:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--quick", "--json", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rows = json.loads(out.read_text())
    meta = json.loads(out.with_name(out.name + ".meta.json").read_text())
    return rows, meta, proc.stdout


@pytest.mark.timeout(1000)
def test_every_row_present_once(quick_run: tuple[list[dict], dict, str]) -> None:
    rows, _meta, _out = quick_run
    assert isinstance(rows, list)
    names = [r["name"] for r in rows]
    assert len(names) == len(set(names)), "duplicate row names"
    assert names == all_expected()


@pytest.mark.timeout(1000)
def test_row_schema(quick_run: tuple[list[dict], dict, str]) -> None:
    rows, _meta, _out = quick_run
    for r in rows:
        for key in ROW_KEYS:
            assert key in r, f"{r.get('name')}: missing {key}"
        assert isinstance(r["name"], str) and r["name"]
        assert isinstance(r["unit"], str) and r["unit"]
        for key in ("value", "baseline_value", "ratio"):
            assert r[key] is None or (isinstance(r[key], (int, float)) and math.isfinite(r[key])), (r["name"], key)
        assert r["baseline"] is None or isinstance(r["baseline"], str)
        assert r["target"] is None or isinstance(r["target"], str)
        assert r["met"] in (None, True, False)
        assert isinstance(r["skipped"], bool)
        if r["skipped"]:
            assert r["note"], f"{r['name']}: skipped without a reason"
            assert r["met"] is None
        if r["met"] is not None:
            assert r["target"], f"{r['name']}: met without a target"
        if r["ratio"] is not None and r["baseline_value"] is None:
            # A ratio needs a baseline (by name at least).
            assert r["baseline"], r["name"]


@pytest.mark.timeout(1000)
def test_in_process_rows_measured(quick_run: tuple[list[dict], dict, str]) -> None:
    """Sections 1-3 need no tools beyond the project: our values are always there."""
    rows, _meta, _out = quick_run
    for r in rows:
        if r["section"] in (1, 2, 3):
            assert r["value"] is not None and math.isfinite(r["value"]), r["name"]
            if not r["name"].endswith("_minus"):
                # A "minus" row is a difference of two medians (ControlStack's own
                # bookkeeping): near zero it may come out below zero on a noisy machine.
                assert r["value"] > 0, r["name"]


@pytest.mark.timeout(1000)
def test_rotorpy_rows(quick_run: tuple[list[dict], dict, str]) -> None:
    rows, _meta, _out = quick_run
    cmp_rows = [r for r in rows if r["name"].startswith(("plant.step.", "controller.stack", "controller.composite"))]
    assert cmp_rows
    for r in cmp_rows:
        if _have("rotorpy"):
            assert not r["skipped"] and r["ratio"] is not None and r["baseline_value"] is not None, r["name"]
        else:
            assert r["skipped"] and ROTORPY_MISSING in r["note"] and r["ratio"] is None, r["name"]


@pytest.mark.timeout(1000)
def test_meta_and_printout(quick_run: tuple[list[dict], dict, str]) -> None:
    _rows, meta, out = quick_run
    m = meta["machine"]
    for key in ("nproc", "cpu_model", "python", "numpy"):
        assert m.get(key), key
    assert meta["quick"] is True
    # Where the time goes is printed for the plant step and the controller step.
    assert "plant.step.paper: top functions" in out
    assert "controller.stack: top functions" in out
    assert "where one controller step goes" in out
    assert "targets met:" in out
