"""The station's fast frame splitter and packer (gcs_occupy.wire) give what pymavlink gives.

Every datagram here is parsed twice: by pymavlink alone, and by the splitter with pymavlink
taking over where it stops (as GroundStation._receive does). The messages must agree in
order, type, header, bytes and, for the ones decoded in full, every field.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import pytest
from runs import PAPER_MISSION

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_occupy.link import encode
from gcs_occupy.link.encode import Outbound
from gcs_occupy.link.flavour import ARDUCOPTER, ARDUPLANE, PX4, mode_request
from gcs_occupy.mission import load_mission
from gcs_occupy.wire import FramePacker, FrameSplitter, RawFrame

DECODED = ["HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ADSB_VEHICLE",
           "STATUSTEXT", "NAMED_VALUE_INT", "COMMAND_ACK", "SERVO_OUTPUT_RAW"]


def _sender(sysid: int = 3, compid: int = 1) -> Any:
    return mavlink.MAVLink(None, sysid, compid)


def _frames(mav: Any) -> list[bytes]:
    """One of each kind: scalars, strings, a numeric-array message, trailing zeros, a
    message only logged, an extension field."""
    return [
        mavlink.MAVLink_heartbeat_message(2, 12, 0x81, 4, 4, 3).pack(mav),
        mavlink.MAVLink_global_position_int_message(
            1234, 473977420, 85455940, 488000, 120000, -2200, 31000, -5, 9000).pack(mav),
        mavlink.MAVLink_local_position_ned_message(1234, 1.5, -2.25, -120.0, 300.0, 1.0,
                                                   0.0).pack(mav),
        mavlink.MAVLink_adsb_vehicle_message(0xE0C2A1, 473900000, 85400000, 1, 2000000,
                                             9000, 53000, 0, b"TGT", 7, 1, 31, 0).pack(mav),
        mavlink.MAVLink_statustext_message(6, b"target destroyed by 2").pack(mav),
        mavlink.MAVLink_named_value_int_message(12300, b"LS_DONE", 17).pack(mav),
        mavlink.MAVLink_command_ack_message(176, 0, 0, 0, 255, 190).pack(mav),
        mavlink.MAVLink_attitude_message(1234, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0).pack(mav),
        mavlink.MAVLink_servo_output_raw_message(1, 0, *([1500] * 16)).pack(mav),
        mavlink.MAVLink_vfr_hud_message(0.0, 0.0, 0, 0, 0.0, 0.0).pack(mav),  # all zeros
    ]


def _pymavlink(data: bytes) -> list[Any]:
    parser = mavlink.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    return parser.parse_buffer(data) or []


def _split(data: bytes) -> tuple[list[Any], int]:
    splitter = FrameSplitter(DECODED)
    assert splitter.available
    fast, stop = splitter.split(data)
    parser = mavlink.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    return fast + (parser.parse_buffer(data[stop:]) or []), stop


def _same(a: Any, b: Any) -> None:
    assert a.get_type() == b.get_type()
    assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
    assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (
        b.get_srcSystem(), b.get_srcComponent(), b.get_seq())
    ha, hb = a.get_header(), b.get_header()
    assert (ha.msgId, ha.incompat_flags, ha.compat_flags, ha.mlen) == (
        hb.msgId, hb.incompat_flags, hb.compat_flags, hb.mlen)
    if not isinstance(b, RawFrame):
        assert a.to_dict() == b.to_dict()
        assert _attributes(a) == _attributes(b)  # the raw strings, CRC, payload too


def _attributes(msg: Any) -> dict[str, Any]:
    return {k: bytes(v) if isinstance(v, bytearray) else v for k, v in vars(msg).items()
            if k != "_header"}


def test_plain_frames_are_split_as_pymavlink_parses_them() -> None:
    frames = _frames(_sender())
    data = b"".join(frames)
    ours, stop = _split(data)
    theirs = _pymavlink(data)
    assert stop == len(data)  # all plain: pymavlink has nothing left to do
    assert len(ours) == len(theirs) == len(frames)
    for a, b in zip(theirs, ours, strict=True):
        _same(a, b)
    kinds = {m.get_type(): isinstance(m, RawFrame) for m in ours}
    assert not kinds["GLOBAL_POSITION_INT"] and kinds["ATTITUDE"] and kinds["VFR_HUD"]
    done = next(m for m in ours if m.get_type() == "NAMED_VALUE_INT")
    assert done.name == "LS_DONE" and done.value == 17 and done.time_boot_ms == 12300
    text = next(m for m in ours if m.get_type() == "STATUSTEXT")
    assert text.text == "target destroyed by 2"


@pytest.mark.parametrize("spoil", ["mavlink1", "signed", "bad_crc", "garbage", "truncated",
                                   "unknown_id"])
def test_the_splitter_stops_at_anything_else_and_pymavlink_takes_over(spoil: str) -> None:
    good = _frames(_sender())
    if spoil == "mavlink1":
        odd = mavlink.MAVLink_global_position_int_message(
            1234, 473977420, 85455940, 488000, 120000, -2200, 31000, -5, 9000).pack(
            _sender(), force_mavlink1=True)
        assert odd[0] == 0xFE
    elif spoil == "signed":
        mav = _sender()
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        odd = _frames(mav)[1]
    elif spoil == "bad_crc":
        frame = bytearray(good[1])
        frame[12] ^= 0x40
        odd = bytes(frame)
    elif spoil == "garbage":
        odd = b"\x00\x11garbage\xfd"
    elif spoil == "truncated":
        odd = good[1][:-5]
    else:
        frame = bytearray(good[1])
        frame[7:10] = (0xFFFF00).to_bytes(3, "little")
        odd = bytes(frame)
    data = b"".join(good[:3]) + odd + b"".join(good[3:])
    ours, stop = _split(data)
    assert stop == sum(len(f) for f in good[:3])  # the plain frames before it, no more
    theirs = _pymavlink(data)
    assert [m.get_type() for m in ours] == [m.get_type() for m in theirs]
    for a, b in zip(theirs, ours, strict=True):
        if a.get_type() in ("BAD_DATA", "UNKNOWN_16776960"):
            assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
            continue
        _same(a, b)


# -- packing ---------------------------------------------------------------------------------
@dataclass
class _Setpoint:
    course_rad: float = 0.7
    speed_mps: float = 450.0
    alt_m: float = 1000.0
    lead_xy_m: tuple[float, float] = (3456.9, 2950.5)
    loiter: bool = False


def _outbound() -> list[Outbound]:
    """Every kind of message the station sends."""
    origin = load_mission(PAPER_MISSION).origin
    out = [encode.heartbeat_gcs(), encode.lockstep_grant(12.3, 7), encode.arm(2),
           encode.set_mode(1, mode_request(PX4, "OFFBOARD")),
           encode.takeoff(3, 500.0, origin), encode.message_interval(1, 33, 10.0),
           encode.timesync_request(123_456_789_000), encode.param_set_real(1, "SIM_SPEEDUP", 2.5),
           encode.weapon_release(2, PX4, 9), encode.weapon_release(2, ARDUPLANE, 9)]
    for flavour in (PX4, ARDUCOPTER, ARDUPLANE):
        for loiter in (False, True):
            out += encode.setpoint_messages(flavour, 3, _Setpoint(loiter=loiter), origin,
                                            time_boot_ms=1234)
    return out


def test_the_packer_gives_pymavlinks_bytes_for_everything_the_station_sends() -> None:
    packer = FramePacker()
    mav = _sender(255, 190)
    for seq, message in enumerate(_outbound() * 30):  # the sequence number wraps at 256
        ours = packer.pack(message.name, message.fields, mav.seq, 255, 190)
        theirs = getattr(mav, message.name.lower() + "_encode")(**message.fields).pack(mav)
        assert ours == theirs, message
        assert ours is not None and ours[4] == seq % 256
        mav.seq = (mav.seq + 1) % 256  # as the station does after each frame


def test_the_packer_leaves_to_pymavlink_what_it_does_not_do() -> None:
    packer = FramePacker()
    fields = dict(encode.heartbeat_gcs().fields)
    assert packer.pack("HEARTBEAT", {**fields, "colour": 1}, 0, 255, 190) is None
    assert packer.pack("HEARTBEAT", {**fields, "custom_mode": -1}, 0, 255, 190) is None
    assert packer.pack("HEARTBEAT", {k: v for k, v in fields.items() if k != "type"}, 0, 255,
                       190) is None
    assert packer.pack("NO_SUCH_MESSAGE", {}, 0, 255, 190) is None
    controls = {"time_usec": 0, "controls": [0.0] * 16, "mode": 0, "flags": 0}
    assert packer.pack("HIL_ACTUATOR_CONTROLS", controls, 0, 255, 190) is None  # an array


def test_a_one_field_message_and_reordered_fields_decode_as_pymavlink_decodes_them() -> None:
    """The constructor's arguments come from the wire-order values in one call: a message
    of a single field (given alone, not as a sequence) and ones whose wire order differs
    from the field order are the objects pymavlink builds."""
    mav = _sender()
    frames = [mavlink.MAVLink_mission_item_reached_message(7).pack(mav),
              mavlink.MAVLink_global_position_int_message(
                  1, 2, 3, 4, 5, -6, 7, -8, 9).pack(mav),
              mavlink.MAVLink_set_position_target_global_int_message(
                  1000, 2, 1, 6, 3576, 473977000, 85456000, 120.5, 1.0, -2.0, 0.5, 0.0, 0.0,
                  0.0, 0.25, 0.0).pack(mav)]
    assert any(list(c.orders) != sorted(c.orders) for c in (
        mavlink.MAVLink_set_position_target_global_int_message,))  # reordered on the wire
    splitter = FrameSplitter(["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT",
                              "SET_POSITION_TARGET_GLOBAL_INT"])
    data = b"".join(frames)
    ours, stop = splitter.split(data)
    assert stop == len(data)
    theirs = _pymavlink(data)
    assert len(ours) == len(theirs) == 3
    for a, b in zip(theirs, ours, strict=True):
        assert not isinstance(b, RawFrame)
        _same(a, b)
        assert list(vars(a)) == list(vars(b))  # the same attributes in the same order
    assert ours[0].seq == 7
