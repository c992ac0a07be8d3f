"""ExperienceBatch bytes written and recognised without building msgpack objects.

An ExperienceBatch is a msgpack map holding 15 array maps ``{dtype, shape, data}``
(PROTOCOL.md §Encoding). Packing and unpacking those ~150 small msgpack objects (keys,
dtype names, shape lists, maps) costs more than everything else a simulator or the
learner does with a batch. Yet for one batch *shape* — the sizes (m, H, W, n, k, S, A,
G) — every byte between the arrays' data is fixed: keys, dtype names, shapes and bin
headers. A ``Layout`` holds those bytes, made once per shape by msgpack itself:

* ``encode`` writes a batch as the header fields, then (head, data) for each array,
  then the events, with one ``bytes.join``: each array's bytes are copied once,
  straight from numpy, and the result is exactly what ``msgpack.packb`` gives for the
  same map (the golden vectors pin that);
* ``recognise`` compares a recent layout's heads with a message at their offsets and,
  when all of them match, returns zero-copy views of the data in place (the frames are
  never copied). A message in any other form — fields in another order, unknown
  fields, integers not in msgpack's shortest form, a shape not seen recently, or any
  malformation — returns None, and the codec parses it with ``msgpack.unpackb`` and
  checks it field by field, naming what is wrong.

Both ways give the same batch for the same bytes: msgpack is a prefix code, so bytes
that match a layout's heads at every offset, and end right after the events, are the
encoding of exactly that map. The checks of ``ExperienceBatch.check`` run either way.
"""

from __future__ import annotations

import math
import operator
import struct
import threading

import msgpack
import numpy as np

from protocol.messages import ExperienceBatch

SCHEMA = ExperienceBatch.SCHEMA
SHAPES: dict[str, str] = {
    "frame_ids": "m", "frames": "mhw", "stack": "nk", "next_stack": "nk", "sensors": "ns",
    "next_sensors": "ns", "action": "na", "actor": "n", "rewards": "ng", "meta_reward": "n",
    "terminated": "n", "truncated": "n", "episode": "n", "step": "n", "weights_version": "n",
}  # fmt: skip
"""Each array's shape in the batch's sizes m, H, W, n, k, S, A, G (PROTOCOL.md)."""
# (field, wire dtype name, wire dtype, shape letters) in wire order: ExperienceBatch's own
_ARRAYS: tuple[tuple[str, str, np.dtype, str], ...] = tuple(
    (name, np.dtype(dtype).name, np.dtype(dtype).newbyteorder("<"), SHAPES[name])
    for name, dtype in ExperienceBatch.ARRAY_DTYPES.items()
)
FIELDS = tuple(name for name, *_ in _ARRAYS)
_DIMS = "mhwnksag"
_N_FIELDS = 4 + len(_ARRAYS) + 1  # schema, sim, incarnation, seq, the arrays, event

# msgpack's own bytes for the fixed parts: a map16 header, then key/value pairs in order
_START = b"\xde" + struct.pack(">H", _N_FIELDS) + msgpack.packb("schema") + msgpack.packb(SCHEMA)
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

    def __init__(self, dims: tuple[int, ...]) -> None:
        self.dims = dims
        size_of = dict(zip(_DIMS, dims, strict=True))
        heads, starts, offsets, shapes, dtypes = [], [], [], [], []
        pos = 0
        for name, dtype_name, dtype, letters in _ARRAYS:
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
        n = size_of["n"]
        self.no_events = (None,) * n
        self.no_events_bytes = _EVENT + msgpack.packb(self.no_events)  # the usual tail
        self._head_getters: dict[int, operator.itemgetter] = {}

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
        return getter(data)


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

    def get(self, dims: tuple[int, ...]) -> Layout:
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


def dims_of(batch: ExperienceBatch) -> tuple[int, ...]:
    """(m, H, W, n, k, S, A, G) of a batch whose shapes agree (``check`` passed)."""
    m, h, w = batch.frames.shape
    n, k = batch.stack.shape
    return (m, h, w, n, k, batch.sensors.shape[1], batch.action.shape[1], batch.rewards.shape[1])


def encode(batch: ExperienceBatch) -> bytes:
    """The msgpack bytes of a checked batch; equal to ``msgpack.packb`` of its wire map."""
    layout = LAYOUTS.get(dims_of(batch))
    parts = [_PREFIX, msgpack.packb(batch.sim), _INCARNATION, msgpack.packb(int(batch.incarnation)),
             _SEQ, msgpack.packb(int(batch.seq))]  # fmt: skip
    d = batch.__dict__
    for name, head, dtype in zip(FIELDS, layout.heads, layout.dtypes, strict=True):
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
        return b"".join(np.ascontiguousarray(p) if isinstance(p, np.ndarray) else p
                        for p in parts)  # fmt: skip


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


def recognise(data: bytes, unpack_events) -> tuple[dict, tuple[int, ...]] | None:
    """The fields and dims of a batch in the canonical form of a recent layout, or None.

    ``unpack_events(tail)`` parses the bytes after the ``event`` key (msgpack with the
    decoder's limits); the arrays are read-only views into ``data``.
    """
    if not data.startswith(_PREFIX):
        return None
    try:
        got = _read_str(data, len(_PREFIX))
        if got is None or not data.startswith(_INCARNATION, got[1]):
            return None
        sim, pos = got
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
    fields: dict = {"sim": sim, "incarnation": incarnation, "seq": seq}
    for name, dtype, offset, shape in zip(
        FIELDS, layout.dtypes, layout.offsets, layout.shapes, strict=True
    ):
        fields[name] = np.ndarray(shape, dtype, data, start + offset)
    fields["event"] = tuple(events)
    return fields, layout.dims
