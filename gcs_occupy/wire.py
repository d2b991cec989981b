"""Unsigned MAVLink 2 frames, parsed and packed without pymavlink's per-frame machinery.

Shared by the ground station (gcs_occupy.link) and usable by the fleet (sim_link): it knows
frames, not links. Parsing:

pymavlink's ``parse_buffer`` walks a datagram one frame at a time through a byte buffer,
re-slices it several times per frame and builds a message object for every frame; for the
dozen frames a vehicle's telemetry brings each planning period that is the ground station's
largest cost after the planner. :class:`FrameSplitter` does the common case directly:
complete, unsigned MAVLink 2 frames with a known message id and a good CRC. Each one the
station handles becomes the very message object pymavlink's ``decode`` builds (same class,
fields, header, buffer, CRC); one it only logs becomes a :class:`RawFrame` (its header and
bytes, no fields). At the first frame that is anything else (MAVLink 1, signed, truncated,
garbage, a bad CRC, an unknown id) it stops and says where, and the caller hands the rest
to pymavlink, which parses, counts and rejects exactly as before.
"""

from __future__ import annotations

import inspect
import operator
import struct
from collections.abc import Iterable, Mapping
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_MAGIC_V2 = 253
_HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3)
_FRAME_OVERHEAD = _HEADER_LEN + 2  # + CRC
_crc16: Any = getattr(mavlink, "mcrf4xx", None)  # fastcrc's, when installed
_HEADER = struct.Struct("<BBBBBBBHB")


class RawFrame:
    """A frame passed on undecoded: what the station needs of a message it only logs."""

    __slots__ = ("_header", "_msgbuf", "_type")

    def __init__(self, name: str, header: Any, msgbuf: bytes) -> None:
        self._type = name
        self._header = header
        self._msgbuf = msgbuf

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:
        return int(self._header.srcSystem)

    def get_srcComponent(self) -> int:
        return int(self._header.srcComponent)

    def get_seq(self) -> int:
        return int(self._header.seq)

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def get_header(self) -> Any:
        return self._header


def _reorder(orders: Iterable[int]) -> Any:
    """``values -> [values[i] for i in orders]`` as one C call (a tuple; a field's value
    itself for a message of one field, which itemgetter returns alone: wrapped again)."""
    order = tuple(orders)
    if len(order) == 1:
        k = order[0]
        return lambda values: (values[k],)
    return operator.itemgetter(*order)


class FrameSplitter:
    """Splits datagrams into messages; ``decoded``: the message names built in full."""

    def __init__(self, decoded: Iterable[str]) -> None:
        wanted = frozenset(decoded)
        # msgid -> (class, crc_extra byte, payload size, unpack, the constructor's
        # arguments from the unpacked wire-order values (None: numeric arrays), has
        # strings, decode?)
        self._layouts: dict[int, tuple[Any, bytes, int, Any, Any, bool, bool]] = {}
        for msgid, cls in mavlink.mavlink_map.items():
            scalar_or_chars = all(n == 1 for n in cls.lengths)  # no numeric arrays
            self._layouts[msgid] = (cls, bytes((cls.crc_extra,)), cls.unpacker.size,
                                    cls.unpacker.unpack,
                                    _reorder(cls.orders) if scalar_or_chars else None,
                                    "char" in cls.fieldtypes, cls.msgname in wanted)

    @property
    def available(self) -> bool:
        """False without a C CRC (the pure-Python one would make this slower, not faster)."""
        return _crc16 is not None

    def split(self, data: bytes) -> tuple[list[Any], int]:
        """The messages of ``data``'s leading run of plain frames, and the offset where that
        run ends (``len(data)`` when it is the whole datagram)."""
        out: list[Any] = []
        if _crc16 is None:
            return out, 0
        layouts = self._layouts
        header_cls = mavlink.MAVLink_header
        crc16 = _crc16
        n = len(data)
        o = 0
        while o < n:
            if n - o < _FRAME_OVERHEAD or data[o] != _MAGIC_V2 or data[o + 2] != 0:
                break
            length = data[o + 1]
            end = o + _FRAME_OVERHEAD + length
            if end > n:
                break
            layout = layouts.get(data[o + 7] | data[o + 8] << 8 | data[o + 9] << 16)
            if layout is None:
                break
            cls, extra, size, unpack, orders, chars, decode = layout
            crc = data[end - 2] | data[end - 1] << 8
            if crc16(extra, crc16(data[o + 1:end - 2], 0xFFFF)) != crc:
                break
            if decode and orders is None:
                break  # numeric arrays: pymavlink's decode regroups them
            frame = bytes(data[o:end])
            header = header_cls(cls.id, 0, data[o + 3], length, data[o + 4], data[o + 5],
                                data[o + 6])
            if decode:
                payload = frame[_HEADER_LEN:-2]
                if length < size:  # MAVLink 2 strips trailing zeros
                    payload += bytes(size - length)
                elif length > size:  # a newer dialect's extension fields
                    payload = payload[:size]
                values = unpack(payload)
                fields = orders(values)
                if chars:  # strings end at their first NUL, as pymavlink's decode has them
                    fields = [v.rstrip(b"\0") if isinstance(v, bytes) else v for v in fields]
                msg = cls(*fields)
                msg._msgbuf = frame
                msg._payload = frame[6:-2]  # as pymavlink sets it
                msg._crc = crc
                msg._header = header
                out.append(msg)
            else:
                out.append(RawFrame(cls.msgname, header, frame))
            o = end
        return out, o


_PackLayout = tuple[tuple[str, ...], frozenset[str], dict[str, Any], Any, bytes, int]


class FramePacker:
    """Packs messages as ``mav.<name>_encode(**fields).pack(mav)`` does for an unsigned
    MAVLink 2 sender (the same bytes: wire order, trailing zeros stripped down to one byte,
    CRC with the message's extra byte), from a name and a field mapping.

    :meth:`pack` returns None for what it does not do (numeric arrays, a missing field, a
    value the wire format cannot hold, no C CRC): the caller lets pymavlink pack it (and
    report the error); it advances no sequence number itself.
    """

    def __init__(self) -> None:
        # name -> (wire-order field names, their set, defaults, packer, crc extra, msgid)
        self._layouts: dict[str, _PackLayout | None] = {}

    def _layout(self, name: str) -> _PackLayout | None:
        layout = None
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message", None)
        # no numeric arrays (``lengths`` counts a string as one field)
        if cls is not None and _crc16 is not None and all(n == 1 for n in cls.lengths):
            # the defaults of pymavlink's encode method (HEARTBEAT's mavlink_version = 3)
            encoder = getattr(mavlink.MAVLink, f"{name.lower()}_encode", cls.__init__)
            params = inspect.signature(encoder).parameters
            names = tuple(cls.ordered_fieldnames)
            defaults = {k: params[k].default for k in names
                        if params[k].default is not inspect.Parameter.empty}
            layout = (names, frozenset(names), defaults, cls.unpacker.pack,
                      bytes((cls.crc_extra,)), cls.id)
        self._layouts[name] = layout
        return layout

    def pack(self, name: str, fields: Mapping[str, Any], seq: int, sysid: int,
             compid: int) -> bytes | None:
        layout = self._layouts[name] if name in self._layouts else self._layout(name)
        if layout is None:
            return None
        names, name_set, defaults, pack, extra, msgid = layout
        try:
            if len(fields) == len(names):
                values = [fields[k] for k in names]
            else:
                if not fields.keys() <= name_set:
                    return None  # pymavlink refuses an unknown field: let it say so
                merged = {**defaults, **fields}
                values = [merged[k] for k in names]
            payload: bytes = pack(*values)
        except (KeyError, struct.error, TypeError, OverflowError):
            return None
        stripped = payload.rstrip(b"\0") or payload[:1]
        body = _HEADER.pack(_MAGIC_V2, len(stripped), 0, 0, seq & 0xFF, sysid, compid,
                            msgid & 0xFFFF, msgid >> 16) + stripped
        crc: int = _crc16(extra, _crc16(body[1:], 0xFFFF))
        return body + crc.to_bytes(2, "little")
