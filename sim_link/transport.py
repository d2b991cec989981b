"""Links: MAVLink encoding, UDP / TCP / shared-port sockets, signing checks, input hygiene.

The only module that turns outbound data ``(index, name, fields)`` into bytes and bytes
into pymavlink messages. One :class:`Encoder` per vehicle (its own ``MAVLink`` object with
the vehicle's sysid, component 1, sequence numbers and, with a key, MAVLink 2 signing),
gathered in an :class:`EncoderSet` whose arrays let :func:`encode_batch` frame a
:class:`Batch` (one message type for many vehicles, payloads packed by :class:`Packer` in
pymavlink's own layout) with headers and X.25 CRCs computed as arrays: pymavlink's bytes,
without a Python call per frame. Signed frames always go through pymavlink.
Encoded frames are coalesced into datagrams of at most ``MAX_DATAGRAM`` bytes, the way
PX4 fills its UDP buffers, and sent from non-blocking sockets.

Inbound, a :class:`Receiver` per link (or per TCP client) parses bytes robustly. Garbage,
truncated frames, bad CRCs and unknown message ids are counted and dropped; a message for
another sysid is counted and dropped; with a signing key, commands and setpoints
(``PROTECTED``) must carry a valid signature from that key with a fresh timestamp, others
(heartbeats, requests) are accepted either way so telemetry keeps flowing.

Signing follows :mod:`gcs_occupy.signing`, the ground station's rules exactly: the same key
derivation (64 hex digits raw, else a passphrase), the same check, and timestamps that
persist across restarts (role ``fleet``), so a command captured before a restart and
replayed after it is refused (``rx_replay_rejected``).

Bounded: a UDP link sends to at most :data:`UdpLink.MAX_PEERS` addresses (a peer silent for
:data:`PEER_IDLE_S` is forgotten; ``rx_peers_refused`` counts datagrams from addresses beyond
the cap, which are still read but get no output); a TCP link serves at most
:data:`TcpLink.MAX_CLIENTS` ground stations (``tcp_clients_refused``) and drops output for a
client whose unsent buffer exceeds :data:`TcpLink.MAX_BUFFER` (``tx_dropped_full``).
"""

from __future__ import annotations

import asyncio
import inspect
import logging
import re
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, overload

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_occupy.signing import SignatureCheck, shared_state, signing_key, timestamp_now
from gcs_occupy.wire import FrameSplitter

log = logging.getLogger(__name__)

__all__ = ["Batch", "Encoder", "EncoderSet", "Link", "Packed", "Packer", "Receiver", "TcpLink",
           "UdpLink", "encode_batch", "encode_batch_into", "packs_directly", "signing_key",
           "unsigned_batches"]

MAX_DATAGRAM = 1200
PEER_IDLE_S = 30.0
"""Wall seconds after which a silent UDP peer (other than the link's own destination) is
forgotten."""
PROTECTED = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_SET", "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET", "MISSION_COUNT", "MISSION_ITEM",
    "MISSION_ITEM_INT", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MANUAL_CONTROL",
    "RC_CHANNELS_OVERRIDE", "SETUP_SIGNING", "FILE_TRANSFER_PROTOCOL",
    "NAMED_VALUE_INT",  # the lockstep grant
})

_CLASSES: dict[str, Any] = {}


def message_class(name: str) -> Any:
    cls = _CLASSES.get(name)
    if cls is None:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        _CLASSES[name] = cls
    return cls


class _NullFile:
    def write(self, data: bytes) -> None:
        pass


_NULL = _NullFile()


_HEADER = struct.Struct("<BBBBBBBHB")
_CRC16 = getattr(mavlink, "mcrf4xx", None)
_REQUIRED = object()


class _Layout:
    """How pymavlink packs one message with only scalar fields, to do the same faster.

    ``MAVLink_..._message(**fields).pack(mav)`` for such a message is: the class's
    ``unpacker`` struct over the fields in wire order (``ordered_fieldnames``; extension
    fields default as the constructor says), trailing zero bytes stripped (at least one
    byte kept), the MAVLink 2 header, and the CRC over header (without the magic), payload
    and ``crc_extra``. Unsigned frames only; the regression test checks the bytes agree.
    """

    __slots__ = ("crc_extra", "defaults", "msg_hi", "msg_lo", "name_set", "names", "packer")

    def __init__(self, cls: Any) -> None:
        params = inspect.signature(cls.__init__).parameters
        self.names: tuple[str, ...] = tuple(cls.ordered_fieldnames)
        self.name_set = frozenset(self.names)
        self.defaults: dict[str, Any] = {
            k: (_REQUIRED if params[k].default is inspect.Parameter.empty else params[k].default)
            for k in self.names}
        self.packer: struct.Struct = cls.unpacker
        self.msg_lo = cls.id & 0xFFFF
        self.msg_hi = cls.id >> 16
        self.crc_extra = bytes((cls.crc_extra,))

    @staticmethod
    def of(name: str) -> _Layout | None:
        if name in _LAYOUTS:
            return _LAYOUTS[name]
        layout: _Layout | None = None
        try:
            cls = message_class(name)
            params = inspect.signature(cls.__init__).parameters
            if (_CRC16 is not None and not any(cls.array_lengths)
                    and not any(ft == "char" for ft in cls.fieldtypes)
                    and set(params) - {"self"} == set(cls.ordered_fieldnames)
                    and isinstance(getattr(cls, "unpacker", None), struct.Struct)):
                layout = _Layout(cls)
        except Exception:  # unknown name etc.: the generic path reports it
            layout = None
        _LAYOUTS[name] = layout
        return layout


_LAYOUTS: dict[str, _Layout | None] = {}


def packs_directly(name: str) -> bool:
    """Whether an unsigned ``name`` with its fields as a dict is packed without pymavlink
    (scalar fields, no strings: :class:`Encoder`'s own struct path)."""
    return (_LAYOUTS[name] if name in _LAYOUTS else _Layout.of(name)) is not None

_NUMPY_CODES = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4",
                "q": "<i8", "Q": "<u8", "f": "<f4", "d": "<f8"}
_FORMAT_TOKEN = re.compile(r"(\d*)([a-zA-Z])")


class Packer:
    """One message type's payload as a numpy record, to pack a whole batch of vehicles at
    once (``np.zeros(n, dtype)``, one column assignment per field, one ``tobytes``).

    The record is pymavlink's own ``unpacker`` format field for field, so a row's bytes are
    what ``struct.pack`` gives for the same values (floats round to float32 the same way;
    integers must already be in range: builders clip them, numpy would wrap).
    """

    __slots__ = ("_headers", "crc_extra", "defaults", "dtype", "msg_hi", "msg_lo", "names",
                 "row_struct", "size", "zeros")

    def __init__(self, cls: Any) -> None:
        fmt: str = cls.unpacker.format
        if not fmt.startswith("<"):
            raise ValueError(f"{cls.__name__}: not a little-endian layout ({fmt})")
        tokens = _FORMAT_TOKEN.findall(fmt[1:])
        names = list(cls.ordered_fieldnames)
        if len(tokens) != len(names):
            raise ValueError(f"{cls.__name__}: {fmt} does not match {names}")
        formats: list[Any] = []
        for count, code in tokens:
            if code == "s":
                formats.append(f"S{count or 1}")
            elif int(count or 1) > 1:
                formats.append((_NUMPY_CODES[code], (int(count),)))
            else:
                formats.append(_NUMPY_CODES[code])
        self.dtype = np.dtype({"names": names, "formats": formats})
        self.size = int(cls.unpacker.size)
        # Scalar fields only: a few rows go through pymavlink's own struct (pack_rows).
        self.names: tuple[str, ...] = tuple(names)
        self.row_struct: struct.Struct | None = (
            cls.unpacker if isinstance(cls.unpacker, struct.Struct)
            and all(int(count or 1) == 1 or code == "s" for count, code in tokens) else None)
        self.zeros: tuple[Any, ...] = tuple(b"" if code == "s" else 0 for _, code in tokens)
        if self.dtype.itemsize != self.size:
            raise ValueError(f"{cls.__name__}: record of {self.dtype.itemsize} bytes, "
                             f"pymavlink packs {self.size}")
        params = inspect.signature(cls.__init__).parameters
        self.defaults = {k: params[k].default for k in names
                         if params[k].default is not inspect.Parameter.empty}
        self.msg_lo = cls.id & 0xFFFF
        self.msg_hi = cls.id >> 16
        self.crc_extra = bytes((cls.crc_extra,))
        self._headers: dict[int, tuple[np.ndarray, int]] = {}

    def pack(self, rows: int, values: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``rows`` payloads as a ``(rows, size)`` byte array and each one's MAVLink 2
        length (trailing zero bytes dropped, at least one kept); ``values``: field -> array
        or list of ``rows`` values or one value for every row; fields not given take the
        constructor's defaults (extensions). A value numpy cannot store in the field raises
        (TypeError, ValueError; OverflowError for a Python int out of range)."""
        rec = np.zeros(rows, self.dtype)
        for k, v in values.items():
            rec[k] = v
        for k, v in self.defaults.items():
            if k not in values and v:
                rec[k] = v
        raw = rec.view(np.uint8).reshape(rows, self.size)
        nonzero = raw != 0
        # length = 1 + index of the last non-zero byte (1 for an all-zero payload)
        lengths = self.size - np.argmax(nonzero[:, ::-1], axis=1)
        lengths[~nonzero.any(axis=1)] = 1
        return raw, lengths

    def pack_rows(self, rows: int, values: dict[str, Any]) -> list[bytes] | None:
        """What :meth:`pack` gives row by row (each payload truncated to its MAVLink 2
        length) through the message's struct, cheaper than a record for a few rows; None
        when a value is not one struct takes as it is (then :meth:`pack` decides, and
        raises where it raises)."""
        st = self.row_struct
        if st is None or not values.keys() <= self.dtype.fields.keys():  # type: ignore[union-attr]
            return None
        per_row: list[Any] = []
        for k, zero in zip(self.names, self.zeros, strict=True):
            if k in values:
                v = values[k]
                if isinstance(v, np.ndarray | list):
                    if len(v) != rows:
                        return None
                elif isinstance(v, tuple):
                    return None
                else:
                    v = [v] * rows
            else:
                v = [self.defaults.get(k) or zero] * rows
            per_row.append(v)
        try:
            packed = [st.pack(*row) for row in zip(*per_row, strict=True)]
        except (struct.error, TypeError, OverflowError, ValueError):
            return None
        return [p.rstrip(b"\0") or p[:1] for p in packed]

    def header(self, length: int) -> tuple[np.ndarray, int]:
        """A frame's header for a ``length``-byte payload (magic, length, flags, the message
        id; sequence number and ids left 0) and the CRC of everything fixed in it and of
        ``crc_extra`` (see :func:`_crc_table`). Cached per length."""
        cached = self._headers.get(length)
        if cached is None:
            lo, hi = self.msg_lo, self.msg_hi
            row = np.array([253, length, 0, 0, 0, 0, 0, lo & 0xFF, lo >> 8, hi], np.uint8)
            table, constant = _crc_table(length)
            fixed = constant ^ int(table[9 + length, self.crc_extra[0]])
            for j in (0, 1, 2, 6, 7, 8):  # covered byte j is header byte j + 1
                fixed ^= int(table[j, row[j + 1]])
            cached = self._headers[length] = (row, fixed)
        return cached

    @staticmethod
    def of(name: str) -> Packer:
        packer = _PACKERS.get(name)
        if packer is None:
            packer = _PACKERS[name] = Packer(message_class(name))
        return packer


_PACKERS: dict[str, Packer] = {}
_CRC_TABLES: dict[int, tuple[np.ndarray, int]] = {}


def _crc_table(length: int) -> tuple[np.ndarray, int]:
    """The X.25 CRC of a MAVLink 2 frame with a ``length``-byte payload, as a table.

    The CRC is linear (over GF(2)) in the bytes it covers: the header after the magic
    (covered byte ``j`` is header byte ``j + 1``), the payload (covered ``9 ..``) and
    ``crc_extra`` (covered ``9 + length``). So it is ``constant ^ XOR over j of
    table[j, byte_j]``: one gather for a whole batch instead of one call per frame.
    Cached per length (the same for every message type)."""
    cached = _CRC_TABLES.get(length)
    if cached is None:
        assert _CRC16 is not None
        m = 9 + length + 1
        table = np.array([[_CRC16(bytes(j) + bytes((b,)) + bytes(m - 1 - j), 0)
                           for b in range(256)] for j in range(m)], dtype=np.uint16)
        cached = _CRC_TABLES[length] = (table, int(_CRC16(bytes(m), 0xFFFF)))
    return cached


class Packed(Mapping[str, Any]):
    """One vehicle's message of a packed batch: its payload bytes, and its fields as a
    read-only mapping (the keys its builder gave; what tests, signing and pymavlink read).

    ``columns`` is the batch's field -> column (array or list: one value per row) or shared
    value dict, ``row`` this
    vehicle's row in it; the payload was packed for the whole batch by :meth:`Packer.pack`,
    so :meth:`Encoder.encode` only adds the header and the CRC.
    """

    __slots__ = ("columns", "packer", "payload", "row")

    def __init__(self, packer: Packer, payload: bytes, values: dict[str, Any],
                 row: int) -> None:
        self.packer = packer
        self.payload = payload
        self.columns = values
        self.row = row

    def __getitem__(self, key: str) -> Any:
        v = self.columns[key]
        if isinstance(v, np.ndarray | list):
            v = v[self.row]
        return v.item() if isinstance(v, np.generic) else v

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        return len(self.columns)

    def __repr__(self) -> str:
        return f"Packed({dict(self)!r})"


class Batch:
    """One message type said by several vehicles at once, packed in one go.

    ``index``: the fleet indices (row ``r`` is vehicle ``index[r]``; ``vehicles`` the same as
    a list); ``values``:
    field -> column (one value per row) or one value for every row; with ``shared`` one
    payload said by all. The fleet encodes a batch with :func:`encode_batch` (headers and
    CRCs as arrays); :meth:`messages` gives the same as ``(index, name, fields)`` for
    everyone else (tests, signing, link faults).
    """

    __slots__ = ("_lengths", "_payloads", "_raw", "index", "name", "packer", "shared", "values",
                 "vehicles")

    def __init__(self, name: str, index: np.ndarray, values: dict[str, Any],
                 shared: bool = False) -> None:
        self.name = name
        self.index = index
        self.vehicles: list[int] = index.tolist()
        self.values = values
        self.shared = shared
        self.packer = Packer.of(name)
        rows = 1 if shared else index.size
        # A few rows (a small fleet, sent message by message) through the struct, the
        # record only if encode_batch asks for it; from STRUCT_MAX_ROWS on the record.
        self._payloads = (self.packer.pack_rows(rows, values) if rows < STRUCT_MAX_ROWS
                          else None)
        self._raw: np.ndarray | None = None
        self._lengths: np.ndarray | None = None
        if self._payloads is None:
            self._raw, self._lengths = self.packer.pack(rows, values)

    @property
    def raw(self) -> np.ndarray:
        """The payloads as a ``(rows, size)`` byte array (untruncated)."""
        if self._raw is None:
            self._raw, self._lengths = self.packer.pack(
                1 if self.shared else self.index.size, self.values)
        return self._raw

    @property
    def lengths(self) -> np.ndarray:
        """Each row's MAVLink 2 payload length."""
        if self._lengths is None:
            self.raw  # noqa: B018  (packs both)
        assert self._lengths is not None
        return self._lengths

    def payload(self, row: int) -> bytes:
        r = 0 if self.shared else row
        if self._payloads is not None:
            return self._payloads[r]
        return self.raw[r, :int(self.lengths[r])].tobytes()

    def messages(self) -> list[tuple[int, str, Packed]]:
        name, packer, values = self.name, self.packer, self.values
        if self.shared:
            one = Packed(packer, self.payload(0), values, 0)
            return [(i, name, one) for i in self.vehicles]
        return [(i, name, Packed(packer, self.payload(r), values, r))
                for r, i in enumerate(self.vehicles)]


STRUCT_MAX_ROWS = 8
"""Batches of fewer rows pack through the message's struct (fleet.BATCH_MIN_VEHICLES: a
fleet that small sends message by message)."""

_OFFSETS = np.arange(300, dtype=np.intp) * 256  # beyond any MAVLink frame's 9 + 255 + 1


def _encode_groups(batch: Batch, encoders: EncoderSet
                   ) -> list[tuple[bytes, int, np.ndarray | None]]:
    """The frames of ``batch`` as ``(data, frame_size, rows)`` per payload length (usually
    one group, ``rows`` None: every row in order), each group's frames back to back."""
    pk = batch.packer
    index = batch.index
    rows = index.size
    seqs = encoders.seq[index]
    encoders.seq[index] = seqs + np.uint8(1)  # one sequence number per frame, mod 256
    raw, lengths = batch.raw, batch.lengths
    if batch.shared:
        raw, lengths = np.broadcast_to(raw, (rows, pk.size)), np.repeat(lengths, rows)
    first = int(lengths[0])
    groups: list[tuple[int, np.ndarray | None]] = (
        [(first, None)] if bool((lengths == first).all()) else
        [(int(n), np.flatnonzero(lengths == n)) for n in np.unique(lengths)])
    out = []
    for n, sel in groups:
        who, seq = (index, seqs) if sel is None else (index[sel], seqs[sel])
        payload = (raw if sel is None else raw[sel])[:, :n]
        header, fixed = pk.header(n)
        table = _crc_table(n)[0]
        size = 12 + n
        frame = np.empty((who.size, size), np.uint8)
        frame[:, :10] = header
        frame[:, 4] = seq
        frame[:, 5] = encoders.sysid[who]
        frame[:, 6] = encoders.compid[who]
        frame[:, 10:10 + n] = payload
        # table rows are 256 apart in the flat table: covered byte j, value b is j * 256 + b
        crc = np.bitwise_xor.reduce(table.ravel()[_OFFSETS[9:9 + n, None] + payload.T],
                                    axis=0)
        crc ^= table[3][seq]
        crc ^= encoders.id_crc(n)[who]
        crc ^= fixed
        frame[:, 10 + n] = crc & 0xFF
        frame[:, 11 + n] = crc >> 8
        out.append((frame.tobytes(), size, sel))
    return out


def encode_batch(batch: Batch, encoders: EncoderSet) -> list[bytes]:
    """The frames of ``batch``, one per row in row order, from each vehicle's (unsigned)
    encoder: headers, payloads and X.25 CRCs as arrays, per payload length."""
    rows = batch.index.size
    frames: list[bytes] = [b""] * rows
    for data, size, sel in _encode_groups(batch, encoders):
        where = range(rows) if sel is None else sel.tolist()
        for k, r in enumerate(where):
            frames[r] = data[k * size:(k + 1) * size]
    return frames


def encode_batch_into(batch: Batch, encoders: EncoderSet, link: Link) -> None:
    """The same frames, all to one link (a shared port) without cutting them apart."""
    for data, size, _ in _encode_groups(batch, encoders):
        link.send_blob(data, size)


def unsigned_batches() -> bool:
    """Whether :func:`encode_batch` can run here (it needs fastcrc, as pymavlink's fast CRC)."""
    return _CRC16 is not None


class _SharedSeqMAVLink(mavlink.MAVLink):  # type: ignore[misc]
    """pymavlink's MAVLink whose sequence number is one cell of an :class:`EncoderSet`'s
    array (so a batch advances many vehicles' at once; pymavlink reads it as before)."""

    def __init__(self, seqs: np.ndarray, k: int, sysid: int, compid: int) -> None:
        self._seqs = seqs
        self._k = k
        super().__init__(_NULL, srcSystem=sysid, srcComponent=compid)

    @property
    def seq(self) -> int:
        return int(self._seqs[self._k])

    @seq.setter
    def seq(self, value: int) -> None:
        self._seqs[self._k] = value & 0xFF


class Encoder:
    """One vehicle's MAVLink sender state: sysid, sequence, signing."""

    def __init__(self, sysid: int, key: bytes | None = None, link_id: int = 0,
                 compid: int = 1, mav: Any = None) -> None:
        self.mav = (mavlink.MAVLink(_NULL, srcSystem=sysid, srcComponent=compid)
                    if mav is None else mav)
        self.errors = 0
        self.signed = key is not None
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            shared_state(key, "fleet").register(self.mav.signing)  # above the last run's

    def encode(self, name: str, fields: Mapping[str, Any]) -> bytes | None:
        mav = self.mav
        if type(fields) is Packed and _CRC16 is not None and not self.signed:
            # Pre-packed payload: the header, the CRC over it, the payload and crc_extra.
            pk = fields.packer
            payload = fields.payload
            seq = mav.seq
            body = _HEADER.pack(253, len(payload), 0, 0, seq, mav.srcSystem,
                                mav.srcComponent, pk.msg_lo, pk.msg_hi) + payload
            crc: int = _CRC16(pk.crc_extra, _CRC16(memoryview(body)[1:], 0xFFFF))
            mav.seq = (seq + 1) & 0xFF
            return body + crc.to_bytes(2, "little")
        if self.signed:
            # Signing time follows the clock (pymavlink only adds 1 per frame).
            now = timestamp_now()
            if mav.signing.timestamp < now:
                mav.signing.timestamp = now
        else:
            layout = _LAYOUTS[name] if name in _LAYOUTS else _Layout.of(name)
            if layout is not None:
                frame = self._fast(layout, fields)
                if frame is not None:
                    mav.seq = (mav.seq + 1) & 0xFF
                    return frame
        try:
            data: bytes = message_class(name)(**fields).pack(mav)
        except Exception:
            self.errors += 1
            if self.errors <= 3:
                log.exception("cannot encode %s %r", name, fields)
            return None
        mav.seq = (mav.seq + 1) & 0xFF
        return data

    def _fast(self, layout: _Layout, fields: Mapping[str, Any]) -> bytes | None:
        """The frame pymavlink would pack, or None to let pymavlink do it (and complain)."""
        try:
            names = layout.names
            if len(fields) == len(names):
                values = [fields[k] for k in names]
            elif fields.keys() <= layout.name_set:
                merged = {**layout.defaults, **fields}
                values = [merged[k] for k in names]
                if _REQUIRED in values:
                    return None
            else:
                return None
            payload: bytes = layout.packer.pack(*values)
        except (KeyError, struct.error, TypeError, OverflowError):
            return None
        stripped = payload.rstrip(b"\0") or payload[:1]
        mav = self.mav
        header = _HEADER.pack(253, len(stripped), 0, 0, mav.seq, mav.srcSystem,
                              mav.srcComponent, layout.msg_lo, layout.msg_hi)
        body = header + stripped
        assert _CRC16 is not None
        crc: int = _CRC16(body[1:] + layout.crc_extra, 0xFFFF)
        return body + crc.to_bytes(2, "little")


class EncoderSet(Sequence[Encoder]):
    """The fleet's encoders, one per vehicle (``encoders[i]``), with their sequence numbers,
    system and component ids also as arrays for :func:`encode_batch`."""

    def __init__(self, sysids: Sequence[int], key: bytes | None = None,
                 compid: int = 1) -> None:
        n = len(sysids)
        self.seq = np.zeros(n, np.uint8)
        self.sysid = np.array(sysids, np.uint8)
        self.compid = np.full(n, compid, np.uint8)
        self._items = [Encoder(sid, key, compid=compid,
                               mav=_SharedSeqMAVLink(self.seq, k, sid, compid))
                       for k, sid in enumerate(sysids)]
        self._id_crc: dict[int, np.ndarray] = {}

    def id_crc(self, length: int) -> np.ndarray:
        """Each vehicle's system and component ids' part of its frames' CRC, for a
        ``length``-byte payload (covered bytes 4 and 5, :func:`_crc_table`)."""
        part = self._id_crc.get(length)
        if part is None:
            table = _crc_table(length)[0]
            part = self._id_crc[length] = table[4][self.sysid] ^ table[5][self.compid]
        return part

    @overload
    def __getitem__(self, i: int) -> Encoder: ...
    @overload
    def __getitem__(self, i: slice) -> list[Encoder]: ...

    def __getitem__(self, i: int | slice) -> Encoder | list[Encoder]:
        return self._items[i]

    def __len__(self) -> int:
        return len(self._items)


class Receiver:
    """Robust MAVLink parsing, routing by sysid and signature checks for one byte stream."""

    def __init__(
        self,
        sysids: list[int],
        deliver: Callable[[int, Any], None],
        counters: Counter[str],
        key: bytes | None = None,
    ) -> None:
        self.sysids = sysids
        self.index_of = {sid: k for k, sid in enumerate(sysids)}
        self.deliver = deliver
        self.counters = counters
        self.key = key
        self.check = SignatureCheck(key, shared_state(key, "fleet")) if key is not None else None
        self._new_parser()

    def _new_parser(self) -> None:
        self.mav = mavlink.MAVLink(_NULL, srcSystem=0, srcComponent=0)
        self.mav.robust_parsing = True

    def feed(self, data: bytes) -> None:
        c = self.counters
        c["rx_bytes"] += len(data)
        msgs: list[Any] = []
        if not self.mav.buf_len():  # nothing left over from earlier bytes
            # The plain frames directly (gcs_occupy.wire); pymavlink from the first other one.
            msgs, stop = _SPLITTER.split(data)
            data = data[stop:]
        if data:
            try:
                msgs += self.mav.parse_buffer(data) or []
            except Exception:
                c["rx_parser_error"] += 1
                self._new_parser()
        for msg in msgs:
            try:
                self._one(msg)
            except Exception:
                c["rx_dispatch_error"] += 1
                log.exception("dropping a message that could not be routed")

    def _one(self, msg: Any) -> None:
        c = self.counters
        name = msg.get_type()
        if name == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                c["rx_bad_crc"] += 1
            elif "prefix" in reason:
                c["rx_garbage"] += 1
            else:
                c["rx_bad_frame"] += 1
            return
        if name.startswith("UNKNOWN"):
            c["rx_unknown_msgid"] += 1
            return
        c["rx_msgs"] += 1
        if self.key is not None and name in PROTECTED and not self._signature_ok(msg):
            return
        target = getattr(msg, "target_system", None)
        if target is None or target == 0:
            for k in range(len(self.sysids)):
                self.deliver(k, msg)
            return
        index = self.index_of.get(int(target))
        if index is None:
            c["rx_other_sysid"] += 1
            return
        self.deliver(index, msg)

    def _signature_ok(self, msg: Any) -> bool:
        assert self.check is not None
        verdict = self.check.check(bytes(msg.get_msgbuf()), msg.get_header().incompat_flags,
                                   msg.get_srcSystem(), msg.get_srcComponent())
        self.counters[_VERDICT_COUNTER[verdict]] += 1
        if verdict == "ok":
            self.check.state.maybe_save()
            return True
        return False


_SPLITTER = FrameSplitter(cls.msgname for cls in mavlink.mavlink_map.values())
_VERDICT_COUNTER = {"ok": "rx_signed_ok", "unsigned": "rx_unsigned_rejected",
                    "bad_signature": "rx_badsig_rejected", "replay": "rx_replay_rejected",
                    "stale": "rx_stale_signature_rejected"}


class DatagramBatcher:
    """Coalesces frames per destination into datagrams of at most MAX_DATAGRAM bytes."""

    def __init__(self, send: Callable[[bytes], None]) -> None:
        self.send = send
        self.buf = bytearray()

    def add(self, frame: bytes) -> None:
        if self.buf and len(self.buf) + len(frame) > MAX_DATAGRAM:
            self.flush()
        self.buf += frame

    def flush(self) -> None:
        if self.buf:
            data = bytes(self.buf)
            self.buf.clear()
            self.send(data)


class Link:
    """A link carrying one or more vehicles (``indices``) to ground stations."""

    kind = "link"

    def __init__(self, indices: list[int], sysids: list[int], host: str, port: int,
                 deliver: Callable[[int, Any], None], key: bytes | None) -> None:
        self.indices = indices
        self.link_sysids = [sysids[k] for k in indices]
        self.host = host
        self.port = port
        self.counters: Counter[str] = Counter()
        self._deliver_local = deliver
        self.key = key
        # before_input: called before a read's bytes are parsed (the fleet brings its world
        # up to the wall clock first, so input lands at its mission time); on_input after.
        self.before_input: Callable[[], None] | None = None
        self.on_input: Callable[[], None] | None = None

    def _deliver(self, local_k: int, msg: Any) -> None:
        self._deliver_local(self.indices[local_k], msg)

    def make_receiver(self) -> Receiver:
        return Receiver(self.link_sysids, self._deliver, self.counters, self.key)

    def save_signing_state(self) -> None:
        if self.key is not None:
            shared_state(self.key, "fleet").save()

    def send_frame(self, frame: bytes) -> None:
        raise NotImplementedError

    def send_blob(self, data: bytes, frame_size: int) -> None:
        """Frames of ``frame_size`` bytes each, back to back in ``data``."""
        for pos in range(0, len(data), frame_size):
            self.send_frame(data[pos:pos + frame_size])

    def flush(self) -> None:
        raise NotImplementedError

    async def start(self) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        raise NotImplementedError

    def connection_strings(self) -> tuple[str, str]:
        """(MAVSDK style, pymavlink/MAVProxy style) for a ground station."""
        raise NotImplementedError


class UdpLink(Link):
    """PX4 habit: the vehicle sends to ``host:port`` and hears the GCS's replies.

    The socket binds an ephemeral port; a ground station listens with
    ``udpin://host:port``. Any address that sends to the vehicle also gets its output.
    """

    kind = "udp"
    MAX_PEERS = 8

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.sock: socket.socket | None = None
        self.dest = (self.host, self.port)
        self.peers: dict[tuple[str, int], DatagramBatcher] = {}
        self.peer_heard: dict[tuple[str, int], float] = {}  # wall time, for expiry
        self.receiver = self.make_receiver()
        self._loop: asyncio.AbstractEventLoop | None = None

    def _sender(self, addr: tuple[str, int]) -> Callable[[bytes], None]:
        def send(data: bytes) -> None:
            assert self.sock is not None
            try:
                self.sock.sendto(data, addr)
                self.counters["tx_datagrams"] += 1
            except BlockingIOError:
                self.counters["tx_dropped_full"] += 1
            except OSError:
                self.counters["tx_errors"] += 1
        return send

    async def start(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        except OSError:
            pass
        sock.bind((self.host, 0))
        self.sock = sock
        self.peers[self.dest] = DatagramBatcher(self._sender(self.dest))
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(sock.fileno(), self._readable)

    def _readable(self) -> None:
        assert self.sock is not None
        if self.before_input is not None:
            self.before_input()
        for _ in range(256):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.counters["rx_errors"] += 1
                break
            addr = (addr[0], addr[1])
            if addr not in self.peers:
                self._new_peer(addr)
            if addr in self.peers:
                self.peer_heard[addr] = time.monotonic()
            self.receiver.feed(data)
        if self.on_input is not None:
            self.on_input()

    def _new_peer(self, addr: tuple[str, int]) -> None:
        if len(self.peers) >= self.MAX_PEERS:
            cutoff = time.monotonic() - PEER_IDLE_S
            for old in [p for p in self.peers if p != self.dest
                        and self.peer_heard.get(p, 0.0) < cutoff]:
                self.peers.pop(old)
                self.peer_heard.pop(old, None)
                self.counters["peers_expired"] += 1
        if len(self.peers) < self.MAX_PEERS:
            self.peers[addr] = DatagramBatcher(self._sender(addr))
        else:
            self.counters["rx_peers_refused"] += 1

    def send_frame(self, frame: bytes) -> None:
        self.counters["tx_msgs"] += 1
        for batcher in self.peers.values():
            # DatagramBatcher.add, inlined.
            buf = batcher.buf
            if buf and len(buf) + len(frame) > MAX_DATAGRAM:
                batcher.flush()
            buf += frame

    def send_blob(self, data: bytes, frame_size: int) -> None:
        # send_frame per frame, as whole runs of frames per datagram
        self.counters["tx_msgs"] += len(data) // frame_size
        view = memoryview(data)
        for batcher in self.peers.values():
            buf = batcher.buf
            pos, end = 0, len(data)
            while pos < end:
                room = (MAX_DATAGRAM - len(buf)) // frame_size * frame_size
                if room <= 0:
                    if buf:
                        batcher.flush()
                        continue
                    room = frame_size  # a frame bigger than a datagram goes alone
                buf += view[pos:pos + room]
                pos += room

    def flush(self) -> None:
        for batcher in self.peers.values():
            batcher.flush()

    async def close(self) -> None:
        if self.sock is not None:
            if self._loop is not None:
                self._loop.remove_reader(self.sock.fileno())
            self.sock.close()
            self.sock = None
        self.save_signing_state()

    def connection_strings(self) -> tuple[str, str]:
        return f"udpin://{self.host}:{self.port}", f"udpin:{self.host}:{self.port}"


class TcpLink(Link):
    """ArduPilot SITL habit: the vehicle is a TCP server (5760 + 10 i by default)."""

    kind = "tcp"
    MAX_BUFFER = 1 << 20
    MAX_CLIENTS = 8

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.server: asyncio.base_events.Server | None = None
        self.clients: dict[asyncio.StreamWriter, bytearray] = {}
        self.tasks: set[asyncio.Task[None]] = set()

    async def start(self) -> None:
        self.server = await asyncio.start_server(self._client, self.host, self.port)
        sock = self.server.sockets[0]
        self.port = int(sock.getsockname()[1])

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if len(self.clients) >= self.MAX_CLIENTS:
            self.counters["tcp_clients_refused"] += 1
            writer.close()
            return
        task = asyncio.current_task()
        if task is not None:
            self.tasks.add(task)
        self.clients[writer] = bytearray()
        self.counters["tcp_clients"] += 1
        receiver = self.make_receiver()
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                if self.before_input is not None:
                    self.before_input()
                receiver.feed(data)
                if self.on_input is not None:
                    self.on_input()
        except (ConnectionError, OSError):
            pass
        finally:
            self.clients.pop(writer, None)
            writer.close()
            if task is not None:
                self.tasks.discard(task)

    def send_frame(self, frame: bytes) -> None:
        self.counters["tx_msgs"] += 1
        for buf in self.clients.values():
            buf += frame

    def flush(self) -> None:
        for writer, buf in list(self.clients.items()):
            if not buf:
                continue
            transport = writer.transport
            if transport.is_closing():
                continue
            if transport.get_write_buffer_size() > self.MAX_BUFFER:
                self.counters["tx_dropped_full"] += 1
            else:
                writer.write(bytes(buf))
            buf.clear()

    async def close(self) -> None:
        if self.server is not None:
            self.server.close()
        for writer in list(self.clients):
            writer.close()
        for task in list(self.tasks):
            task.cancel()
        if self.tasks:
            await asyncio.gather(*self.tasks, return_exceptions=True)
        if self.server is not None:
            await self.server.wait_closed()
            self.server = None
        self.save_signing_state()

    def connection_strings(self) -> tuple[str, str]:
        return f"tcp://{self.host}:{self.port}", f"tcp:{self.host}:{self.port}"
