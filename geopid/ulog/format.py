"""ULog message formats: a topic is defined once (name, fields), its format text and packer follow.

The ULog specification (PX4-Autopilot ``docs/en/dev_log/ulog_file_format.md``):

* "Data types": ``int8_t`` .. ``uint64_t``, ``float``, ``double``, ``bool``, ``char``, little
  endian, and fixed-size arrays ``type[n]``; a string ``char[n]`` has no terminating NUL.
* "'F': Format Message": ``message_name:type field;type[n] field;...``; a type may be the name of
  another format (nested use); names use ``a-zA-Z0-9_-/``, field names ``a-zA-Z0-9_``.
* Special field names: ``timestamp`` (``uint64_t``, microseconds, in every format that is
  subscribed); ``_padding*`` (readers ignore it; a trailing padding field is not logged, so a data
  message is shorter by its size, but it counts where the format is nested).

The layout is the one PX4 gives its uORB structs, so that a topic's format text here is the text
PX4's logger writes for the same ``.msg`` (``src/modules/logger/logger.cpp`` ``write_format``:
``"%s:%s", o_name, o_fields``):

* fields sorted by element size, largest first, keeping the ``.msg`` order among equal sizes,
  nested types last (``Tools/msg/templates/uorb/msg.cpp.em``: ``sorted(..., key=sizeof_field_type,
  reverse=True)``);
* ``_paddingN`` (``uint8_t[n]``) inserted before a nested type and at the end, to the next multiple
  of 8 bytes (``Tools/msg/px_generate_uorb_topic_helper.py`` ``add_padding_bytes``);
* a data message carries the struct without its trailing padding (``logger.cpp``:
  ``o_size_no_padding``).

After that sort no builtin field needs alignment padding. ULog readers copy fields unaligned
anyway (the spec: "message fields are not necessarily aligned"), so the ``struct`` format here is
packed little endian (``<``) with the padding as ``x`` bytes.

Samples are flat tuples: :attr:`Topic.value_names` says what each value is (arrays flattened
``q[0]`` .. ``q[3]``; a ``char[n]`` string is one ``bytes`` value). :meth:`Topic.composer` builds
that tuple from the fields a producer has, with the rest at zero, in two C-level steps.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, Final

from geopid.ulog.errors import ULogError

# ULog basic type -> (struct code, size in bytes); the spec's "Data types" table.
BASIC_TYPES: Final[Mapping[str, tuple[str, int]]] = {
    "int8_t": ("b", 1),
    "uint8_t": ("B", 1),
    "int16_t": ("h", 2),
    "uint16_t": ("H", 2),
    "int32_t": ("i", 4),
    "uint32_t": ("I", 4),
    "int64_t": ("q", 8),
    "uint64_t": ("Q", 8),
    "float": ("f", 4),
    "double": ("d", 8),
    "bool": ("?", 1),
    "char": ("c", 1),
}

# Short names for the definitions in geopid.ulog.topics (the .msg type in the comment).
I8: Final = "int8_t"
U8: Final = "uint8_t"  # uint8
I16: Final = "int16_t"
U16: Final = "uint16_t"  # uint16
I32: Final = "int32_t"  # int32
U32: Final = "uint32_t"  # uint32
I64: Final = "int64_t"
U64: Final = "uint64_t"  # uint64
F32: Final = "float"  # float32
F64: Final = "double"  # float64
BOOL: Final = "bool"
CHAR: Final = "char"

PADDING_PREFIX: Final = "_padding"
# PX4 aligns every struct to 8 bytes "because of the 64bit timestamp" (add_padding_bytes).
_ALIGN: Final = 8
# msg_size is a uint16_t (the spec's message header); a data message adds a uint16_t msg_id.
MAX_MESSAGE_SIZE: Final = 0xFFFF

_TOPIC_NAME = re.compile(r"[a-zA-Z0-9_\-/]+")
_FIELD_NAME = re.compile(r"[a-zA-Z0-9_]+")


@dataclass(frozen=True)
class Field:
    """One field of a topic: ``name``, ``type`` (a :data:`BASIC_TYPES` name or a nested
    :class:`Topic`) and ``length`` (0 for a scalar, ``n`` for the fixed array ``type[n]``)."""

    name: str
    type: str | Topic
    length: int = 0

    @property
    def count(self) -> int:
        """Elements: 1 for a scalar, ``length`` for an array."""
        return self.length if self.length > 0 else 1

    @property
    def element_size(self) -> int:
        """Bytes of one element (a nested topic's size includes its trailing padding)."""
        if isinstance(self.type, Topic):
            return self.type.size
        return BASIC_TYPES[self.type][1]

    @property
    def size(self) -> int:
        return self.element_size * self.count

    @property
    def type_text(self) -> str:
        """The field as the format text writes it: ``float[4] q``."""
        base = self.type.name if isinstance(self.type, Topic) else self.type
        return f"{base}[{self.length}] {self.name}" if self.length > 0 else f"{base} {self.name}"


def _sort_key(f: Field) -> int:
    # PX4's sizeof_field_type: the builtin element size; 0 for nested types ("sort them at the end").
    return 0 if isinstance(f.type, Topic) else BASIC_TYPES[f.type][1]


class Topic:
    """A ULog message format: a name and its fields, laid out as PX4 lays out the same ``.msg``.

    ``fields`` are given in ``.msg`` order; :attr:`fields` is the laid-out order with the padding
    fields. ``nested=True`` makes a format that is only used inside others (no ``timestamp``
    required, never subscribed). ``source`` names the definition it follows (a PX4 ``.msg``).

    Derived once, here: :attr:`format_text` (the 'F' message body), :attr:`struct` (the data
    payload: ``timestamp`` then :attr:`value_names`, without trailing padding), :attr:`names`
    (the flattened names a reader such as pyulog shows). Hashing is by identity, so a topic is
    a cheap dict key for the writers.
    """

    def __init__(self, name: str, fields: Iterable[Field], *, nested: bool = False, source: str = "") -> None:
        self.name = name
        self.nested = nested
        self.source = source
        self.declared: tuple[Field, ...] = tuple(fields)
        self._validate()
        self.fields, self.size, self.trailing_padding = _layout(self.declared)
        self.payload_size = self.size - self.trailing_padding
        self.format_text = f"{name}:" + "".join(f.type_text + ";" for f in self.fields)
        self.struct_code = "".join(_code(f) for f in self.fields)
        self.struct = struct.Struct("<" + _strip_trailing_pad(self.struct_code, self.trailing_padding))
        if self.struct.size != self.payload_size:  # the layout and the struct must agree
            raise AssertionError(f"{name}: struct size {self.struct.size} != layout {self.payload_size}")
        if self.payload_size + 2 > MAX_MESSAGE_SIZE or len(self.format_text.encode()) > MAX_MESSAGE_SIZE:
            raise ULogError(f"topic {name!r}: {self.payload_size} bytes do not fit a ULog message (max 65533)")
        self.names: tuple[str, ...] = tuple(_reader_names(self.fields, ""))
        all_values = tuple(_value_names(self.fields, ""))
        self.value_names: tuple[str, ...] = all_values if nested else all_values[1:]
        self.defaults: tuple[Any, ...] = tuple(_defaults(self.fields))[0 if nested else 1 :]
        self._widths = {f.name: _width(f) for f in self.fields}

    def __repr__(self) -> str:
        return f"Topic({self.name!r}, {len(self.declared)} fields, {self.payload_size} B)"

    def renamed(self, name: str) -> Topic:
        """The same fields under another name: PX4's ``# TOPICS`` lines give one ``.msg`` several
        topics (``vehicle_attitude_groundtruth`` is a ``VehicleAttitude.msg``)."""
        return Topic(name, self.declared, nested=self.nested, source=self.source)

    def nested_topics(self) -> list[Topic]:
        """Every format this one uses, innermost first (each once); their 'F' messages must be in the file."""
        out: list[Topic] = []
        for f in self.fields:
            if isinstance(f.type, Topic):
                for t in [*f.type.nested_topics(), f.type]:
                    if t not in out:
                        out.append(t)
        return out

    def composer(self, *names: str) -> Callable[[Sequence[Any]], tuple[Any, ...]]:
        """A function ``values -> sample tuple`` for a producer that has only the fields ``names``.

        ``values`` holds the fields' values in the order of ``names``, flattened (an array field
        takes its ``length`` values, a ``char[n]`` string one ``bytes``); every other field is zero.
        The result is what :meth:`ULogWriter.write <geopid.ulog.writer.ULogWriter.write>` takes after
        the timestamp. Cost per call: a length check, a tuple concatenation and an ``itemgetter``.
        """
        offset = 0 if self.nested else 1  # the timestamp is passed apart from the values
        starts: dict[str, int] = {}
        pos = 0
        for f in self.fields:
            if f.name.startswith(PADDING_PREFIX):
                continue
            starts[f.name] = pos
            pos += self._widths[f.name]
        slot_of_input: dict[int, int] = {}
        n_in = 0
        for nm in names:
            if nm not in starts or (not self.nested and nm == "timestamp"):
                raise ULogError(f"topic {self.name!r} has no value field {nm!r} (fields: {', '.join(starts)})")
            for k in range(self._widths[nm]):
                slot = starts[nm] + k - offset
                if slot in slot_of_input:
                    raise ULogError(f"topic {self.name!r}: field {nm!r} given twice")
                slot_of_input[slot] = n_in
                n_in += 1
        n_values = len(self.value_names)
        index = [slot_of_input.get(j, n_in + j) for j in range(n_values)]
        defaults = self.defaults
        label = f"{self.name}: a composer for {names}"
        # itemgetter returns a bare item for one index and fails for none: pad those cases.
        getter = itemgetter(*index, 0) if n_values == 1 else itemgetter(*index) if n_values else None

        def compose(values: Sequence[Any]) -> tuple[Any, ...]:
            if len(values) != n_in:
                raise ULogError(f"{label} takes {n_in} values, got {len(values)}")
            if getter is None:
                return ()
            out: tuple[Any, ...] = getter(tuple(values) + defaults)
            return out[:1] if n_values == 1 else out

        return compose

    def values(self, **fields: Any) -> tuple[Any, ...]:
        """The sample tuple from keyword fields (arrays as sequences), others zero; the slow,
        readable path for tests and one-off messages (the hot path uses :meth:`composer`)."""
        flat: list[Any] = []
        for nm, v in fields.items():
            if self._widths.get(nm, 1) > 1 or (isinstance(v, Sequence) and not isinstance(v, (bytes, str))):
                flat.extend(v)
            else:
                flat.append(v.encode() if isinstance(v, str) else v)
        return self.composer(*fields)(flat)

    def _validate(self) -> None:
        if not _TOPIC_NAME.fullmatch(self.name) or self.name in BASIC_TYPES:
            raise ULogError(f"invalid ULog message name {self.name!r} (allowed: a-zA-Z0-9_-/, not a basic type)")
        if not self.declared:
            raise ULogError(f"topic {self.name!r} has no fields")
        seen: set[str] = set()
        for f in self.declared:
            if not _FIELD_NAME.fullmatch(f.name):
                raise ULogError(f"topic {self.name!r}: invalid field name {f.name!r} (allowed: a-zA-Z0-9_)")
            if f.name.startswith(PADDING_PREFIX):
                raise ULogError(f"topic {self.name!r}: {f.name!r}: names starting {PADDING_PREFIX!r} are the layout's")
            if f.name in seen:
                raise ULogError(f"topic {self.name!r}: field {f.name!r} defined twice")
            seen.add(f.name)
            if isinstance(f.type, Topic):
                if not f.type.nested:
                    raise ULogError(f"topic {self.name!r}: field {f.name!r} nests {f.type.name!r}, not nested=True")
            elif f.type not in BASIC_TYPES:
                raise ULogError(f"topic {self.name!r}: field {f.name!r} has unknown type {f.type!r}")
            if f.length < 0:
                raise ULogError(f"topic {self.name!r}: field {f.name!r} has a negative length")
        if not self.nested:
            first = self.declared[0]
            if first.name != "timestamp" or first.type != U64 or first.length:
                raise ULogError(f"topic {self.name!r}: the first field must be 'uint64_t timestamp' (microseconds)")


def _layout(declared: Sequence[Field]) -> tuple[tuple[Field, ...], int, int]:
    """PX4's layout: stable size-descending sort, padding before nested types and at the end.

    Returns (fields with padding, struct size with trailing padding, trailing padding bytes).
    """
    ordered = sorted(declared, key=_sort_key, reverse=True)  # sorted() is stable, as PX4's is
    out: list[Field] = []
    size = 0
    n_pad = 0
    for f in ordered:
        if isinstance(f.type, Topic):
            pad = -size % _ALIGN
            if pad:
                out.append(Field(f"{PADDING_PREFIX}{n_pad}", U8, pad))
                n_pad += 1
                size += pad
        out.append(f)
        size += f.size
    trailing = -size % _ALIGN
    if trailing:
        out.append(Field(f"{PADDING_PREFIX}{n_pad}", U8, trailing))
        size += trailing
    return tuple(out), size, trailing


def _code(f: Field) -> str:
    """The struct code of one field: padding as ``x``, a string as ``Ns``, a nested type inline."""
    if f.name.startswith(PADDING_PREFIX):
        return f"{f.count}x"
    if isinstance(f.type, Topic):
        return f.type.struct_code * f.count
    code = BASIC_TYPES[f.type][0]
    if f.type == CHAR and f.length > 0:
        return f"{f.length}s"
    return f"{f.length}{code}" if f.length > 0 else code


def _strip_trailing_pad(code: str, trailing: int) -> str:
    suffix = f"{trailing}x"
    if trailing and code.endswith(suffix):
        return code[: -len(suffix)]
    return code


def _reader_names(fields: Sequence[Field], prefix: str) -> Iterable[str]:
    """Flattened names as a reader lists them (pyulog: ``q[0]``, ``esc[1].rpm``), padding left out."""
    for f in fields:
        if f.name.startswith(PADDING_PREFIX):
            continue
        if isinstance(f.type, Topic):
            if f.length > 0:
                for i in range(f.length):
                    yield from _reader_names(f.type.fields, f"{prefix}{f.name}[{i}].")
            else:
                yield from _reader_names(f.type.fields, f"{prefix}{f.name}.")
        elif f.length > 0:
            yield from (f"{prefix}{f.name}[{i}]" for i in range(f.length))
        else:
            yield prefix + f.name


def _value_names(fields: Sequence[Field], prefix: str) -> Iterable[str]:
    """One name per packed value: as :func:`_reader_names`, but a ``char[n]`` string is one value."""
    for f in fields:
        if f.name.startswith(PADDING_PREFIX):
            continue
        if f.type == CHAR and f.length > 0:
            yield prefix + f.name
        elif isinstance(f.type, Topic):
            if f.length > 0:
                for i in range(f.length):
                    yield from _value_names(f.type.fields, f"{prefix}{f.name}[{i}].")
            else:
                yield from _value_names(f.type.fields, f"{prefix}{f.name}.")
        elif f.length > 0:
            yield from (f"{prefix}{f.name}[{i}]" for i in range(f.length))
        else:
            yield prefix + f.name


def _defaults(fields: Sequence[Field]) -> Iterable[Any]:
    """The zero of each packed value (0, 0.0, False, b"")."""
    for f in fields:
        if f.name.startswith(PADDING_PREFIX):
            continue
        if isinstance(f.type, Topic):
            for _ in range(f.count):
                yield from _defaults(f.type.fields)
        elif f.type == CHAR:
            yield from ([b""] if f.length > 0 else [b"\0"])
        else:
            zero: Any = 0.0 if f.type in (F32, F64) else (False if f.type == BOOL else 0)
            yield from [zero] * f.count


def _width(f: Field) -> int:
    """Values a field takes in a sample tuple."""
    if f.type == CHAR and f.length > 0:
        return 1
    if isinstance(f.type, Topic):
        return len(f.type.value_names) * f.count
    return f.count
