"""Bytes on the wire for every message type, and back (PROTOCOL.md §Encoding): the one
place that knows them. ``encode(msg, limits)`` checks a message and returns its bytes;
``decode(Type, data, limits)`` parses and checks bytes as a ``Type``.

Bulk streams (ExperienceBatch, Weights) are msgpack maps whose numpy arrays travel as
``{"dtype": "float32", "shape": [..], "data": <bin, little-endian>}``; the small
messages are UTF-8 JSON objects, readable by any Zenoh client or a browser. Every
payload names its schema (``"schema": "hddpg.v1.Weights"``) and so does the Zenoh
encoding (``application/msgpack;hddpg.v1.Weights``).

Decoding is safe on hostile bytes: the length is checked against ``Limits`` first,
msgpack runs with every size bound set and extension types refused, JSON refuses
NaN/Infinity, arrays are built with ``np.frombuffer`` only after their byte length is
checked against dtype × shape, nothing is ever unpickled or evaluated, and every failure
is a ``ProtocolError`` naming the field.

**ExperienceBatch without msgpack objects.** A batch is a msgpack map holding 15 array
maps; packing and unpacking those ~150 small msgpack objects (keys, dtype names, shape
lists, maps) costs more than everything else a simulator or the learner does with a
batch. Yet for one batch *shape* — its ``BatchDims`` — every byte between the arrays'
data is fixed: keys, dtype names, shapes and bin headers. A ``Layout`` holds those
bytes, made once per shape by msgpack itself (from ``ExperienceBatch.ARRAY_DTYPES`` and
``ARRAY_SHAPES``):

* ``encode`` writes a batch as the header fields, then (head, data) for each array,
  then the events, with one ``bytes.join``: each array's bytes are copied once,
  straight from numpy, and the result is exactly what ``msgpack.packb`` gives for the
  same map (``experience_to_wire``; the golden vectors pin that);
* ``decode`` compares a recent layout's heads with a message at their offsets and,
  when all of them match, takes zero-copy views of the data in place (the frames are
  never copied). A message in any other form — fields in another order, unknown
  fields, integers not in msgpack's shortest form, a shape not seen recently, or any
  malformation — is parsed with ``msgpack.unpackb`` and checked field by field,
  naming what is wrong.

Both ways give the same batch for the same bytes: msgpack is a prefix code, so bytes
that match a layout's heads at every offset, and end right after the events, are the
encoding of exactly that map. ``ExperienceBatch.check`` runs either way, once.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import operator
import struct
import threading
import types
import typing
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, TypeVar, cast

import msgpack
import numpy as np

from protocol.errors import ProtocolError
from protocol.limits import DEFAULT_LIMITS, Limits
from protocol.messages import (
    BY_SCHEMA,
    BatchDims,
    EvalResult,
    ExperienceBatch,
    ExplorationControl,
    LearnerStatus,
    Message,
    Metrics,
    Weights,
    check_int,
)

if TYPE_CHECKING:
    from typing_extensions import Buffer

M = TypeVar("M", bound=Message)

MSGPACK_MIME = "application/msgpack"
JSON_MIME = "application/json"

WIRE_DTYPES: dict[str, np.dtype] = {
    "float32": np.dtype("<f4"),
    "float16": np.dtype("<f2"),
    "int64": np.dtype("<i8"),
    "uint8": np.dtype("u1"),
    "bool": np.dtype("?"),
}
"""The only dtypes on the wire, by name; multi-byte values are little-endian. float16 is
allowed in Weights only (acting weights over slow links); every other field names its
one dtype."""
WEIGHTS_DTYPES = ("float32", "float16")
_NAME_OF = {np.dtype(np.float32): "float32", np.dtype(np.float16): "float16",
            np.dtype(np.int64): "int64",
            np.dtype(np.uint8): "uint8", np.dtype(np.bool_): "bool"}  # fmt: skip

BULK_TYPES: tuple[type[Message], ...] = (ExperienceBatch, Weights)
JSON_TYPES: tuple[type[Message], ...] = (LearnerStatus, ExplorationControl, EvalResult, Metrics)


def encoding_of(cls: type[Message] | Message) -> str:
    """The Zenoh encoding string of a message type, e.g. ``application/json;hddpg.v1.Metrics``."""
    cls = cls if isinstance(cls, type) else type(cls)
    return f"{MSGPACK_MIME if cls in BULK_TYPES else JSON_MIME};{cls.SCHEMA}"


def type_of_encoding(encoding: object) -> type[Message]:
    """The message type an encoding string names, or ``ProtocolError``."""
    text = str(encoding)
    mime, _, schema = text.partition(";")
    cls = BY_SCHEMA.get(schema)
    if cls is None or mime != encoding_of(cls).partition(";")[0]:
        known = ", ".join(encoding_of(c) for c in BY_SCHEMA.values())
        raise ProtocolError("encoding", f"one of {known}", repr(text)[:120])
    return cls


def encode(msg: Message, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """Check ``msg`` against the spec and return its bytes (``ProtocolError`` if it breaks
    a rule: a sender never emits what a receiver would reject)."""
    if isinstance(msg, ExperienceBatch):
        dims = msg.dims()
        msg.check(limits, dims)
        assert dims is not None  # check raised if the shapes disagree
        data = _encode_experience(msg, dims)  # the bytes of msgpack.packb(experience_to_wire)
        bound = limits.max_bulk_bytes
    elif isinstance(msg, Weights):
        msg.check(limits)
        data = msgpack.packb(_weights_to_wire(msg), use_bin_type=True)
        bound = limits.max_bulk_bytes
    else:
        msg.check(limits)
        data = json.dumps(
            to_json_object(msg), separators=(",", ":"), allow_nan=False, ensure_ascii=False
        ).encode()
        bound = limits.max_json_bytes
    if len(data) > bound:
        raise ProtocolError(type(msg).__name__, f"at most {bound} bytes encoded", f"{len(data)}")
    return data


def decode(cls: type[M], data: Any, limits: Limits | None = None) -> M:
    """Parse and check ``data`` (bytes-like, or a ``zenoh.ZBytes``) as a ``cls`` message;
    every malformed input raises ``ProtocolError`` naming the field."""
    limits = limits or DEFAULT_LIMITS
    raw = _as_bytes(data, cls.__name__)
    if cls is ExperienceBatch:
        return _decode_experience(raw, limits)  # type: ignore[return-value]
    if cls is Weights:
        return _weights_from_wire(_unpack(raw, cls, limits), limits)  # type: ignore[return-value]
    if cls in JSON_TYPES:
        return _json_from_wire(cls, _load_json(raw, cls, limits), limits)
    raise TypeError(f"{cls!r} is not a protocol message type")


def decode_any(data: Any, encoding: object, limits: Limits | None = None) -> Message:
    """Decode by the Zenoh encoding string a sample carries (for show/check tools)."""
    return decode(type_of_encoding(encoding), data, limits)


# ---------------------------------------------------------------- framing


def _as_bytes(data: Any, where: str) -> bytes | bytearray | memoryview:
    if hasattr(data, "to_bytes") and not isinstance(data, int):
        data = data.to_bytes()
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError(where, "bytes", type(data).__name__)
    return data


@functools.lru_cache(maxsize=8)
def _unpacker(limits: Limits) -> functools.partial[Any]:
    """``msgpack.unpackb`` with every size bound set from ``limits``, extension types refused."""
    return functools.partial(
        msgpack.unpackb,
        raw=False,
        use_list=True,
        strict_map_key=True,
        max_str_len=4 * max(limits.max_string_len, limits.max_name_len, 64),  # UTF-8
        max_bin_len=limits.max_bulk_bytes,
        max_array_len=max(limits.max_transitions, limits.max_weight_arrays, 64),
        max_map_len=256,
        max_ext_len=0,
    )


def _check_size(raw: bytes | bytearray | memoryview, name: str, limits: Limits) -> None:
    """A bulk message over the size limit is refused before any parsing."""
    if len(raw) > limits.max_bulk_bytes:
        raise ProtocolError(name, f"at most {limits.max_bulk_bytes} bytes", f"{len(raw)} bytes")


def _unpack(
    raw: bytes | bytearray | memoryview, cls: type[Message], limits: Limits
) -> dict[str, Any]:
    name = cls.__name__
    _check_size(raw, name, limits)
    try:
        obj = _unpacker(limits)(raw)
    except (ValueError, msgpack.UnpackException, RecursionError) as e:
        raise ProtocolError(
            name, "a well-formed msgpack map", str(e)[:120] or type(e).__name__
        ) from None
    return _top_level(obj, cls)


def _load_json(
    raw: bytes | bytearray | memoryview, cls: type[Message], limits: Limits
) -> dict[str, Any]:
    name = cls.__name__
    if len(raw) > limits.max_json_bytes:
        raise ProtocolError(name, f"at most {limits.max_json_bytes} bytes", f"{len(raw)} bytes")

    def no_constants(token: str) -> None:
        raise ValueError(f"{token} is not a JSON number")

    try:
        obj = json.loads(bytes(raw).decode("utf-8"), parse_constant=no_constants)
    except (ValueError, TypeError, RecursionError) as e:
        raise ProtocolError(
            name, "a well-formed UTF-8 JSON object", str(e)[:120] or type(e).__name__
        ) from None
    return _top_level(obj, cls)


def _top_level(obj: Any, cls: type[Message]) -> dict[str, Any]:
    if not isinstance(obj, dict):
        raise ProtocolError(cls.__name__, "a map at the top level", type(obj).__name__)
    schema = obj.get("schema")
    if schema != cls.SCHEMA:
        raise ProtocolError(f"{cls.__name__}.schema", repr(cls.SCHEMA), repr(schema)[:80])
    return obj


def _field(obj: Mapping[str, Any], key: str, path: str) -> Any:
    try:
        return obj[key]
    except KeyError:
        raise ProtocolError(f"{path}.{key}", "a required field", "missing") from None


# ---------------------------------------------------------------- arrays


def array_to_wire(arr: np.ndarray, name: str | None = None) -> dict[str, Any]:
    """The wire map of ``arr``; ``data`` is a zero-copy byte view (msgpack copies it once)."""
    name = name or _NAME_OF[np.dtype(arr.dtype.newbyteorder("="))]
    wire = WIRE_DTYPES[name]
    if arr.dtype != wire or not arr.flags.c_contiguous:  # big-endian host, or a strided view
        arr = np.ascontiguousarray(arr, dtype=wire)
    return {"dtype": name, "shape": list(arr.shape), "data": memoryview(cast("Buffer", arr))}


def array_from_wire(
    obj: Any, path: str, dtype: str, ndim: int | None, max_ndim: int = 8
) -> np.ndarray:
    """Validate dtype, shape and byte length *before* viewing the bytes as an array.

    The common case runs as a few type checks and one multiplication per dimension; the
    precise error (which part, what was expected) is worked out only on failure.
    """
    if type(obj) is not dict:
        raise ProtocolError(path, "an array map {dtype, shape, data}", type(obj).__name__)
    got, shape, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    if got != dtype:
        _field(obj, "dtype", path)
        raise ProtocolError(f"{path}.dtype", repr(dtype), repr(got)[:40])
    if type(shape) is not list:
        _field(obj, "shape", path)
        raise ProtocolError(f"{path}.shape", "a list of sizes", type(shape).__name__)
    if (ndim is not None and len(shape) != ndim) or len(shape) > max_ndim:
        want = f"{ndim} sizes" if ndim is not None else f"at most {max_ndim} sizes"
        raise ProtocolError(f"{path}.shape", want, f"{len(shape)} sizes")
    count = 1
    for i, d in enumerate(shape):
        if type(d) is not int or not 0 <= d < 2**31:
            check_int(d, f"{path}.shape[{i}]", 0, 2**31 - 1)
        count *= d
    if type(data) is not bytes:
        _field(obj, "data", path)
        raise ProtocolError(f"{path}.data", "binary data", type(data).__name__)
    wire = WIRE_DTYPES[dtype]
    if len(data) != count * wire.itemsize:
        raise ProtocolError(
            f"{path}.data", f"{count * wire.itemsize} bytes for {dtype} of shape {tuple(shape)}",
            f"{len(data)}",
        )  # fmt: skip
    arr = np.frombuffer(data, dtype=wire)
    if len(shape) != 1:
        arr = arr.reshape(shape)
    if dtype == "bool" and data.translate(None, b"\x00\x01"):  # a byte other than 0 or 1
        raise ProtocolError(f"{path}.data", "booleans as bytes 0 or 1", "other byte values")
    return arr


# ---------------------------------------------------------------- ExperienceBatch

# (field, wire dtype name, wire dtype, shape in BatchDims letters), in wire order
_EXPERIENCE_ARRAYS: tuple[tuple[str, str, np.dtype, str], ...] = tuple(
    (name, _NAME_OF[np.dtype(dtype)], WIRE_DTYPES[_NAME_OF[np.dtype(dtype)]], letters)
    for (name, dtype), letters in zip(
        ExperienceBatch.ARRAY_DTYPES.items(), ExperienceBatch.ARRAY_SHAPES.values(), strict=True
    )
)
_FIELDS = tuple(name for name, *_ in _EXPERIENCE_ARRAYS)
_N_FIELDS = 4 + len(_EXPERIENCE_ARRAYS) + 1  # schema, sim, incarnation, seq, the arrays, event


def experience_to_wire(b: ExperienceBatch) -> dict[str, Any]:
    """The wire map of a batch (PROTOCOL.md §ExperienceBatch); ``msgpack.packb`` of it is
    byte for byte what ``encode`` writes through the batch's ``Layout``."""
    out: dict[str, Any] = {
        "schema": b.SCHEMA,
        "sim": b.sim,
        "incarnation": int(b.incarnation),
        "seq": int(b.seq),
    }
    for name, wire_name, _, _ in _EXPERIENCE_ARRAYS:
        out[name] = array_to_wire(getattr(b, name), wire_name)
    out["event"] = list(b.event)
    return out


# msgpack's own bytes for the fixed parts: a map16 header, then key/value pairs in order
_START = b"\xde" + struct.pack(">H", _N_FIELDS) + msgpack.packb("schema")
_START += msgpack.packb(ExperienceBatch.SCHEMA)
_SIM = msgpack.packb("sim")
_INCARNATION = msgpack.packb("incarnation")
_SEQ = msgpack.packb("seq")
_EVENT = msgpack.packb("event")
_PREFIX = _START + _SIM


def bin_header(size: int) -> bytes:
    """msgpack's header of a ``bin`` of ``size`` bytes (bin8/16/32: the shortest that fits)."""
    if size < 0x100:
        return b"\xc4" + size.to_bytes(1, "big")
    if size < 0x10000:
        return b"\xc5" + size.to_bytes(2, "big")
    return b"\xc6" + size.to_bytes(4, "big")


class Layout:
    """The fixed bytes of one batch shape: each array's head (key, dtype, shape and bin
    header) and where its data lies, counted from the end of the header fields."""

    def __init__(self, dims: BatchDims) -> None:
        self.dims = dims
        size_of = dims._asdict()
        heads, starts, offsets, shapes, dtypes = [], [], [], [], []
        pos = 0
        for name, dtype_name, dtype, letters in _EXPERIENCE_ARRAYS:
            shape = tuple(size_of[c] for c in letters)
            size = math.prod(shape) * dtype.itemsize
            head = msgpack.packb(name) + b"\x83" + msgpack.packb("dtype")
            head += msgpack.packb(dtype_name) + msgpack.packb("shape") + msgpack.packb(shape)
            head += msgpack.packb("data") + bin_header(size)
            heads.append(head)
            starts.append(pos)
            offsets.append(pos + len(head))
            shapes.append(shape)
            dtypes.append(dtype)
            pos += len(head) + size
        self.heads, self.head_starts, self.offsets = tuple(heads), tuple(starts), tuple(offsets)
        self.shapes, self.dtypes = tuple(shapes), tuple(dtypes)
        self.length = pos  # from the end of the header fields to the end of the last array
        self.no_events = (None,) * dims.n
        self.no_events_bytes = _EVENT + msgpack.packb(self.no_events)  # the usual tail
        self._head_getters: dict[int, operator.itemgetter[Any]] = {}

    def heads_at(self, data: bytes, start: int) -> tuple[bytes, ...]:
        """The bytes of ``data`` where this layout's heads would be, for header fields
        ending at ``start`` (one C-level call: a getter of 15 slices per ``start``)."""
        getter = self._head_getters.get(start)
        if getter is None:
            if len(self._head_getters) > 64:
                self._head_getters = {}
            spans = zip(self.head_starts, map(len, self.heads), strict=True)
            getter = operator.itemgetter(*(slice(start + s, start + s + n) for s, n in spans))
            self._head_getters[start] = getter
        heads: tuple[bytes, ...] = getter(data)
        return heads


class Layouts:
    """The layouts of the batch shapes used most recently, newest first (a simulator sends
    a few: full batches with and without a reset frame, a shorter one at an episode's
    end). Safe to share between threads: readers see an immutable tuple."""

    def __init__(self, capacity: int = 16) -> None:
        self.capacity = capacity
        self._recent: tuple[Layout, ...] = ()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._recent)

    def get(self, dims: BatchDims) -> Layout:
        """The layout of ``dims`` (made by msgpack the first time)."""
        for layout in self._recent:
            if layout.dims == dims:
                break
        else:
            layout = Layout(dims)
        self._use(layout)
        return layout

    def matching(self, data: bytes, start: int) -> Layout | None:
        """The most recent layout whose heads all appear in ``data`` at their offsets."""
        for layout in self._recent:
            if len(data) >= start + layout.length and layout.heads_at(data, start) == layout.heads:
                self._use(layout)
                return layout
        return None

    def _use(self, layout: Layout) -> None:
        if self._recent and self._recent[0] is layout:
            return
        with self._lock:
            rest = tuple(other for other in self._recent if other.dims != layout.dims)
            self._recent = (layout, *rest)[: self.capacity]


LAYOUTS = Layouts()


def _encode_experience(batch: ExperienceBatch, dims: BatchDims) -> bytes:
    """The bytes of a checked batch of sizes ``dims``: ``msgpack.packb`` of its wire map."""
    layout = LAYOUTS.get(dims)
    parts = [_PREFIX, msgpack.packb(batch.sim), _INCARNATION, msgpack.packb(int(batch.incarnation)),
             _SEQ, msgpack.packb(int(batch.seq))]  # fmt: skip
    d = batch.__dict__
    for name, head, dtype in zip(_FIELDS, layout.heads, layout.dtypes, strict=True):
        arr = d[name]
        if arr.dtype is not dtype and arr.dtype != dtype:  # (a big-endian host)
            arr = arr.astype(dtype)
        parts.append(head)
        parts.append(arr)
    if batch.event == layout.no_events:
        parts.append(layout.no_events_bytes)
    else:
        parts.append(_EVENT)
        parts.append(msgpack.packb(batch.event))
    try:
        return b"".join(parts)  # numpy arrays are joined through the buffer protocol
    except (BufferError, TypeError):  # a strided view: make the arrays C-contiguous
        return b"".join(cast("Buffer", np.ascontiguousarray(p)) if isinstance(p, np.ndarray)
                        else p for p in parts)  # fmt: skip


def _decode_experience(raw: bytes | bytearray | memoryview, limits: Limits) -> ExperienceBatch:
    """A batch in the form of a recent layout is viewed in place; anything else is parsed
    by msgpack and checked field by field. Either way ``check`` runs once."""
    _check_size(raw, "ExperienceBatch", limits)
    data = raw if type(raw) is bytes else bytes(raw)  # views must not see later writes
    found = _recognise(data, _unpacker(limits))
    if found is not None:
        fields, layout_dims = found  # the shapes agree with each other: the layout's
        batch = ExperienceBatch.from_checked_arrays(fields)
        batch.check(limits, layout_dims)
        return batch
    batch = _experience_from_wire(_unpack(data, ExperienceBatch, limits))
    dims = batch.dims()
    batch.check(limits, dims)
    if dims is not None:  # (it is: check passed) the next batch of this shape: in place
        LAYOUTS.get(dims)
    return batch


def _recognise(
    data: bytes, unpack_events: Callable[[memoryview], Any]
) -> tuple[dict[str, Any], BatchDims] | None:
    """The fields and dims of a batch in the form of a recent layout, or None.

    ``unpack_events(tail)`` parses the bytes after the ``event`` key (msgpack with the
    decoder's limits); the arrays are read-only views into ``data``.
    """
    if not data.startswith(_PREFIX):
        return None
    try:
        got_sim = _read_str(data, len(_PREFIX))
        if got_sim is None or not data.startswith(_INCARNATION, got_sim[1]):
            return None
        sim, pos = got_sim
        got = _read_uint(data, pos + len(_INCARNATION))
        if got is None or not data.startswith(_SEQ, got[1]):
            return None
        incarnation, pos = got
        got = _read_uint(data, pos + len(_SEQ))
    except IndexError:  # truncated inside the header fields
        return None
    if got is None:
        return None
    seq, start = got
    layout = LAYOUTS.matching(data, start)
    if layout is None:
        return None
    end = start + layout.length
    if len(data) == end + len(layout.no_events_bytes) and data.endswith(layout.no_events_bytes):
        events = layout.no_events
    else:
        if not data.startswith(_EVENT, end):
            return None
        try:
            events = unpack_events(memoryview(data)[end + len(_EVENT) :])
        except (ValueError, msgpack.UnpackException):  # also trailing bytes (ExtraData)
            return None
        if type(events) is not list:
            return None
    fields: dict[str, Any] = {"sim": sim, "incarnation": incarnation, "seq": seq}
    for name, dtype, offset, shape in zip(
        _FIELDS, layout.dtypes, layout.offsets, layout.shapes, strict=True
    ):
        fields[name] = np.ndarray(shape, dtype, data, start + offset)
    fields["event"] = tuple(events)
    return fields, layout.dims


def _read_str(data: bytes, pos: int) -> tuple[str, int] | None:
    """A fixstr or str8 at ``pos`` (names are at most 64 characters)."""
    tag = data[pos]
    if 0xA0 <= tag <= 0xBF:
        size, pos = tag & 0x1F, pos + 1
    elif tag == 0xD9:
        size, pos = data[pos + 1], pos + 2
    else:
        return None
    try:
        return data[pos : pos + size].decode(), pos + size
    except UnicodeDecodeError:
        return None


_UINT_SIZE = {0xCC: 1, 0xCD: 2, 0xCE: 4, 0xCF: 8}  # msgpack uint8 .. uint64


def _read_uint(data: bytes, pos: int) -> tuple[int, int] | None:
    """A msgpack unsigned integer at ``pos`` (anything else, e.g. a negative one: None)."""
    tag = data[pos]
    if tag < 0x80:  # positive fixint
        return tag, pos + 1
    size = _UINT_SIZE.get(tag)
    if size is None or pos + 1 + size > len(data):
        return None
    return int.from_bytes(data[pos + 1 : pos + 1 + size], "big"), pos + 1 + size


def _experience_from_wire(obj: dict[str, Any]) -> ExperienceBatch:
    """The batch a parsed wire map holds, each array validated as it is viewed (its shapes
    and contents are for ``ExperienceBatch.check``)."""
    p = "ExperienceBatch"
    fields: dict[str, Any] = {
        "sim": _field(obj, "sim", p),
        "incarnation": _field(obj, "incarnation", p),
        "seq": _field(obj, "seq", p),
    }
    for name, wire_name, _, letters in _EXPERIENCE_ARRAYS:
        fields[name] = array_from_wire(_field(obj, name, p), f"{p}.{name}", wire_name, len(letters))
    event = _field(obj, "event", p)
    if type(event) is not list:
        raise ProtocolError(f"{p}.event", "a list of null or event names", type(event).__name__)
    fields["event"] = tuple(event)
    return ExperienceBatch.from_checked_arrays(fields)  # arrays have the wire dtypes already


# ---------------------------------------------------------------- Weights


def _weights_to_wire(w: Weights) -> dict[str, Any]:
    arrays = []
    for name, arr in w.arrays.items():
        entry = {"name": name}
        entry.update(array_to_wire(arr))
        arrays.append(entry)
    return {
        "schema": w.SCHEMA,
        "version": int(w.version),
        "update_count": int(w.update_count),
        "time_s": None if w.time_s is None else float(w.time_s),
        "checksum": w.checksum,
        "arrays": arrays,
    }


def _weights_from_wire(obj: dict[str, Any], limits: Limits) -> Weights:
    p = "Weights"
    entries = _field(obj, "arrays", p)
    if not isinstance(entries, list):
        raise ProtocolError(f"{p}.arrays", "a list of named arrays", type(entries).__name__)
    if len(entries) > limits.max_weight_arrays:
        raise ProtocolError(
            f"{p}.arrays", f"at most {limits.max_weight_arrays} arrays", str(len(entries))
        )
    arrays: dict[str, np.ndarray] = {}
    for i, entry in enumerate(entries):
        path = f"{p}.arrays[{i}]"
        if not isinstance(entry, dict):
            raise ProtocolError(path, "a named array map", type(entry).__name__)
        name = _field(entry, "name", path)
        if not isinstance(name, str) or not 0 < len(name) <= limits.max_name_len:
            raise ProtocolError(
                f"{path}.name", f"a name of 1..{limits.max_name_len} characters", repr(name)[:80]
            )
        if name in arrays:
            raise ProtocolError(
                f"{path}.name", "names unique within the message", f"{name!r} twice"
            )
        dtype = entry.get("dtype")
        dtype = dtype if dtype in WEIGHTS_DTYPES else "float32"  # else: the error names it
        arrays[name] = array_from_wire(entry, path, dtype, None, limits.max_weight_ndim)
    checksum = check_int(_field(obj, "checksum", p), f"{p}.checksum", 0, 2**32 - 1)
    time_s = obj.get("time_s")
    w = Weights(
        version=_field(obj, "version", p),
        update_count=_field(obj, "update_count", p),
        arrays=arrays,
        time_s=time_s,
    )
    w.check(limits)
    if w.checksum != checksum:
        raise ProtocolError(f"{p}.checksum", f"CRC-32 {w.checksum} of the arrays", str(checksum))
    return w


# ---------------------------------------------------------------- JSON messages


def to_json_object(msg: Message) -> dict[str, Any]:
    out: dict[str, Any] = {"schema": msg.SCHEMA}
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, tuple):
            v = list(v)
        elif isinstance(v, Mapping):
            v = dict(v)
        out[f.name] = v
    return out


_HINTS: dict[type, dict[str, Any]] = {}


def _is_float_hint(tp: Any) -> bool:
    if tp is float:
        return True
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return float in typing.get_args(tp)
    return False


def _json_from_wire(cls: type[M], obj: dict[str, Any], limits: Limits) -> M:
    hints = _HINTS.setdefault(cls, typing.get_type_hints(cls))
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.name not in obj:
            required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if required:
                raise ProtocolError(f"{cls.__name__}.{f.name}", "a required field", "missing")
            continue
        v = obj[f.name]
        if _is_float_hint(hints[f.name]) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        kwargs[f.name] = v
    msg = cls(**kwargs)
    msg.check(limits)
    return msg
