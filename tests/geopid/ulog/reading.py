"""Test helpers: read a ULog with pyulog and insist on silence; random samples; expected columns."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import random
from collections.abc import Sequence
from typing import Any

import numpy as np
from pyulog import ULog

from geopid.ulog.format import BOOL, CHAR, F32, F64, PADDING_PREFIX, Field, Topic

_INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-32768, 32767),
    "uint16_t": (0, 65535),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def read_quietly(path: str | os.PathLike[str]) -> ULog:
    """``ULog(path)``, asserting pyulog printed nothing (it prints its warnings) and logged nothing."""
    out = io.StringIO()
    handler = _ListHandler()
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            ulog = ULog(os.fspath(path))
    finally:
        root.removeHandler(handler)
    assert out.getvalue() == "", f"pyulog printed: {out.getvalue()!r}"
    assert handler.records == [], f"pyulog logged: {handler.records}"
    assert not ulog.file_corruption, "pyulog flagged the file as corrupt"
    return ulog


class _ListHandler(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record.getMessage())


def _random_scalar(ctype: str, rng: random.Random) -> Any:
    if ctype == F32:
        return rng.uniform(-1e4, 1e4)
    if ctype == F64:
        return rng.uniform(-1e6, 1e6)
    if ctype == BOOL:
        return rng.random() < 0.5
    if ctype == CHAR:
        return bytes((rng.randrange(32, 127),))
    lo, hi = _INT_RANGES[ctype]
    return rng.randint(lo, hi)


def _random_field(f: Field, rng: random.Random) -> list[Any]:
    if f.name.startswith(PADDING_PREFIX):
        return []
    if isinstance(f.type, Topic):
        out: list[Any] = []
        for _ in range(f.count):
            for g in f.type.fields:
                out += _random_field(g, rng)
        return out
    if f.type == CHAR and f.length > 0:
        return [bytes(rng.randrange(33, 127) for _ in range(rng.randrange(0, f.length + 1)))]
    return [_random_scalar(f.type, rng) for _ in range(f.count)]


def random_sample(topic: Topic, rng: random.Random) -> tuple[Any, ...]:
    """Random values for every field of ``topic`` after the timestamp, in ``value_names`` order."""
    fields = topic.fields if topic.nested else topic.fields[1:]
    values: list[Any] = []
    for f in fields:
        values += _random_field(f, rng)
    assert len(values) == len(topic.value_names)
    return tuple(values)


def _reader_columns(f: Field, values: list[Any]) -> list[Any]:
    """The reader's columns of one field from its packed values (a string becomes its bytes)."""
    if f.name.startswith(PADDING_PREFIX):
        return []
    if isinstance(f.type, Topic):
        out: list[Any] = []
        for _ in range(f.count):
            for g in f.type.fields:
                out += _reader_columns(g, values)
        return out
    if f.type == CHAR and f.length > 0:
        raw = values.pop(0).ljust(f.length, b"\0")
        return list(raw)
    return [values.pop(0) for _ in range(f.count)]


def expected_columns(topic: Topic, samples: Sequence[tuple[int, tuple[Any, ...]]]) -> dict[str, np.ndarray]:
    """What a reader should show for ``samples`` ((timestamp, values) pairs): name -> column,
    floats rounded to float32 where the field is a float."""
    rows: list[list[Any]] = []
    for ts, values in samples:
        rest = list(values)
        row: list[Any] = [ts]
        for f in topic.fields[1:]:
            row += _reader_columns(f, rest)
        rows.append(row)
    types = _column_types(topic.fields)
    cols: dict[str, np.ndarray] = {}
    for j, (name, ctype) in enumerate(zip(topic.names, types)):
        col = [r[j] for r in rows]
        cols[name] = np.array(col, dtype=_NP[ctype])
    return cols


def _column_types(fields: Sequence[Field]) -> list[str]:
    out: list[str] = []
    for f in fields:
        if f.name.startswith(PADDING_PREFIX):
            continue
        if isinstance(f.type, Topic):
            for _ in range(f.count):
                out += _column_types(f.type.fields)
        else:
            out += [f.type] * f.count
    return out


_NP = {
    "int8_t": np.int8,
    "uint8_t": np.uint8,
    "int16_t": np.int16,
    "uint16_t": np.uint16,
    "int32_t": np.int32,
    "uint32_t": np.uint32,
    "int64_t": np.int64,
    "uint64_t": np.uint64,
    "float": np.float32,
    "double": np.float64,
    "bool": np.int8,
    "char": np.int8,
}


def assert_topic_data(
    ulog: ULog, topic: Topic, samples: Sequence[tuple[int, tuple[Any, ...]]], multi_id: int = 0
) -> None:
    """The reader's data of ``topic`` equal ``samples`` (float fields to float32 precision, exactly)."""
    [data] = [d for d in ulog.data_list if d.name == topic.name and d.multi_id == multi_id]
    shown = [k for k in data.data if not k.startswith(PADDING_PREFIX) and f".{PADDING_PREFIX}" not in k]
    assert shown == list(topic.names), f"{topic.name}: reader fields differ"
    want = expected_columns(topic, samples)
    for name in topic.names:
        got = data.data[name]
        assert len(got) == len(samples), f"{topic.name}.{name}: {len(got)} rows, wrote {len(samples)}"
        np.testing.assert_array_equal(got, want[name].astype(got.dtype), err_msg=f"{topic.name}.{name}")
