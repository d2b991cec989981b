"""The fleet's packed telemetry path gives pymavlink's frames, byte for byte.

Streamed telemetry leaves the world as :class:`~sim_link.transport.Batch` (one message type
for many vehicles, payloads packed as one numpy record array) and the fleet encodes it with
:func:`~sim_link.transport.encode_batch` (headers and X.25 CRCs as arrays). Each frame must be
what pymavlink packs for the same fields, sequence number and ids; the same fields must come
out of ``World.drain``, and pymavlink must parse the frames back to them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_link import telemetry
from sim_link.testing import mission_variant
from sim_link.transport import (
    MAX_DATAGRAM,
    STRUCT_MAX_ROWS,
    Batch,
    DatagramBatcher,
    Encoder,
    EncoderSet,
    Packed,
    UdpLink,
    encode_batch,
    encode_batch_into,
    message_class,
)
from sim_link.world import World

SCALAR_BUILT = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "HEARTBEAT", "SYS_STATUS")
"""Said vehicle by vehicle in a small fleet (telemetry.SCALAR_MAX_VEHICLES)."""


def _world(flavour: str, gps_fault: bool) -> World:
    w = World(mission_variant(sim={"seed": 3}), flavour=flavour, seed=3,
              wall_epoch_s=1_700_000_000.0)
    if gps_fault:  # GPS_RAW_INT's per-vehicle fix columns
        w.scene.gps_bad[1] = True
    return w


def _pymavlink_frame(name: str, fields: dict[str, Any], sysid: int, seq: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    frame: bytes = message_class(name)(**fields).pack(mav)
    return frame


@pytest.mark.parametrize(("flavour", "gps_fault", "scalar"),
                         [("px4", False, True), ("ardupilot", True, True),
                          ("px4", False, False)])
def test_batches_encode_to_pymavlink_frames(flavour: str, gps_fault: bool, scalar: bool,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """``scalar``: a small fleet's own path (SCALAR_MAX_VEHICLES: positions and the
    autopilots' scalar messages one by one), else every message type batched."""
    if not scalar:
        monkeypatch.setattr(telemetry, "SCALAR_MAX_VEHICLES", 0)
    w = _world(flavour, gps_fault)
    encoders = EncoderSet(w.sysids)
    parser = mavlink.MAVLink(None)
    seen: set[str] = set()
    for _ in range(400):  # 8 s of mission time: every stream, take-off and turns
        w.step()
        for item in w.drain_items():
            if not isinstance(item, Batch):
                # one message (a small fleet's positions and scalar autopilot messages)
                i, name, fields = item
                assert scalar or name not in SCALAR_BUILT
                seen.add(name)
                seq = encoders[i].mav.seq
                assert encoders[i].encode(name, fields) == _pymavlink_frame(
                    name, dict(fields), w.sysids[i], seq)
                continue
            assert not scalar or item.name not in SCALAR_BUILT
            seqs = [encoders[i].mav.seq for i in item.vehicles]
            frames = encode_batch(item, encoders)
            assert len(frames) == len(item.vehicles)
            for (i, name, fields), frame, seq in zip(item.messages(), frames, seqs,
                                                      strict=True):
                seen.add(name)
                assert isinstance(fields, Packed)
                want = _pymavlink_frame(name, dict(fields), w.sysids[i], seq)
                assert frame == want, (name, dict(fields))
                (msg,) = parser.parse_buffer(frame) or [None]
                assert msg is not None and msg.get_type() == name
                assert msg.get_srcSystem() == w.sysids[i] and msg.get_seq() == seq
                for key, value in fields.items():
                    got = getattr(msg, key)
                    if isinstance(value, float):
                        assert got == pytest.approx(value, rel=1e-6, abs=1e-6) or (
                            math.isnan(got) and math.isnan(value))
                    elif isinstance(value, bytes):  # char fields parse as text
                        assert got == value.decode(), (name, key)
                    else:
                        assert got == value, (name, key)
            # the encoders moved on exactly one sequence number per frame
            assert [encoders[i].mav.seq for i in item.vehicles] == [
                (s + 1) & 0xFF for s in seqs]
    assert {"GLOBAL_POSITION_INT", "ATTITUDE", "LOCAL_POSITION_NED", "VFR_HUD", "GPS_RAW_INT",
            "ALTITUDE", "SYSTEM_TIME", "EXTENDED_SYS_STATE", "MISSION_CURRENT",
            # built per vehicle by the autopilots, packed together (arrays included)
            "HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "HOME_POSITION"} <= seen


def test_truncated_and_mixed_lengths_and_a_shared_payload() -> None:
    """Rows whose payloads end in zeros are truncated each to its own length (one batch,
    several lengths), an all-zero payload keeps one byte, a shared payload is said by all."""
    encoders = EncoderSet([1, 2, 3, 4])
    for e, seq in zip(encoders, (0, 7, 255, 128), strict=True):
        e.mav.seq = seq
    values = {"time_boot_ms": np.array([0, 5, 100, 0]), "lat": np.array([0, 1, 2**31 - 1, 0]),
              "lon": 0, "alt": np.array([0, -1, 0, 0]), "relative_alt": 0,
              "vx": np.array([0, 0, -5, 0]), "vy": 0, "vz": 0, "hdg": np.array([0, 0, 0, 7])}
    batch = Batch("GLOBAL_POSITION_INT", np.arange(4), values)
    assert batch.lengths.tolist() == [1, 16, 22, 27]
    seqs = [e.mav.seq for e in encoders]
    frames = encode_batch(batch, encoders)
    for (i, name, fields), frame, seq in zip(batch.messages(), frames, seqs, strict=True):
        assert frame == _pymavlink_frame(name, dict(fields), i + 1, seq)
    adsb = {"ICAO_address": 0xABCDEF, "lat": 1, "lon": 2, "altitude_type": 1, "altitude": 3,
            "heading": 4, "hor_velocity": 5, "ver_velocity": -6, "callsign": b"TGT",
            "emitter_type": 7, "tslc": 1, "flags": 31, "squawk": 0}
    shared = Batch("ADSB_VEHICLE", np.array([3, 1]), adsb, shared=True)
    seqs = [encoders[i].mav.seq for i in (3, 1)]
    for (i, name, fields), frame, seq in zip(shared.messages(), encode_batch(shared, encoders),
                                             seqs, strict=True):
        assert dict(fields) == adsb
        assert frame == _pymavlink_frame(name, adsb, i + 1, seq)


def test_packed_fields_read_like_the_dict_they_replace() -> None:
    batch = Batch("ATTITUDE", np.array([5, 9]), {"time_boot_ms": 40, "roll": np.array([0.5, -0.25]),
                                       "pitch": 0.0, "yaw": np.array([1.0, 2.0]),
                                       "rollspeed": 0.0, "pitchspeed": 0.0,
                                       "yawspeed": np.array([0.1, 0.2])})
    (i0, _, f0), (i1, _, f1) = batch.messages()
    assert (i0, i1) == (5, 9)
    assert dict(f1) == {"time_boot_ms": 40, "roll": -0.25, "pitch": 0.0, "yaw": 2.0,
                        "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.2}
    assert type(f0["roll"]) is float and type(f0["time_boot_ms"]) is int
    assert sorted(f0) == sorted(batch.values) and len(f0) == 7
    # the generic encoder (signing, link faults) packs the same frame from the mapping
    plain, packed = Encoder(6), Encoder(6)
    assert plain.encode("ATTITUDE", dict(f0)) == packed.encode("ATTITUDE", f0)


def test_a_shared_port_gets_the_same_datagrams_from_runs_of_frames() -> None:
    """``encode_batch_into`` (a shared port: runs of frames, no cutting apart) gives the
    datagrams that ``send_frame`` per frame gives, split at frame boundaries."""
    n = 120  # 120 frames of 40 bytes: several datagrams of at most MAX_DATAGRAM
    values = {"time_boot_ms": 1000, "lat": np.arange(n) + 1, "lon": 2, "alt": 3,
              "relative_alt": 4, "vx": 5, "vy": 6, "vz": 7, "hdg": 8}
    batch = Batch("GLOBAL_POSITION_INT", np.arange(n), values)
    sent: dict[str, list[bytes]] = {"frames": [], "runs": []}
    links = {}
    for how in sent:
        link = UdpLink(list(range(n)), list(range(1, n + 1)), "127.0.0.1", 9, lambda i, m: None,
                       None)
        link.peers[("127.0.0.1", 9)] = DatagramBatcher(sent[how].append)
        link.send_frame(b"\xfd" + bytes(30))  # a datagram already part full
        links[how] = link
    for frame in encode_batch(batch, EncoderSet(range(1, n + 1))):
        links["frames"].send_frame(frame)
    encode_batch_into(batch, EncoderSet(range(1, n + 1)), links["runs"])
    for link in links.values():
        link.flush()
    assert sent["runs"] == sent["frames"] and len(sent["runs"]) > 3
    assert all(len(d) <= MAX_DATAGRAM for d in sent["runs"])
    assert links["runs"].counters["tx_msgs"] == links["frames"].counters["tx_msgs"] == n + 1


def test_sequence_numbers_are_shared_by_both_paths() -> None:
    """A vehicle's per-message frames (pymavlink path) and its batched frames use one
    sequence counter, wrapping at 256."""
    encoders = EncoderSet([7, 8])
    encoders[0].mav.seq = 254
    hb = {"type": 1, "autopilot": 12, "base_mode": 0, "custom_mode": 0, "system_status": 3,
          "mavlink_version": 3}
    first = encoders[0].encode("HEARTBEAT", hb)
    values = {"vtol_state": 0, "landed_state": np.array([1, 2])}
    frames = encode_batch(Batch("EXTENDED_SYS_STATE", np.arange(2), values), encoders)
    last = encoders[0].encode("HEARTBEAT", hb)
    assert first is not None and last is not None
    assert [first[4], frames[0][4], last[4], frames[1][4]] == [254, 255, 0, 0]
    assert encoders[0].mav.seq == 1 and encoders[1].mav.seq == 1


@pytest.mark.parametrize(("flavour", "gps_fault"), [("px4", False), ("ardupilot", True)])
def test_a_few_rows_pack_through_the_struct_as_the_record_packs_them(
        flavour: str, gps_fault: bool) -> None:
    """A small fleet's batches (STRUCT_MAX_ROWS) take each row's payload from the message's
    struct: byte for byte the record's truncated rows, for every message the fleet builds."""
    w = _world(flavour, gps_fault)
    assert w.n < STRUCT_MAX_ROWS
    by_struct = 0
    for _ in range(400):
        w.step()
        for item in w.drain_items():
            if not isinstance(item, Batch):
                continue
            rows = 1 if item.shared else len(item.vehicles)
            raw, lengths = item.packer.pack(rows, item.values)
            record = [raw[r, :int(lengths[r])].tobytes() for r in range(rows)]
            assert [item.payload(r) for r in range(rows)] == record, item.name
            by_struct += item.packer.pack_rows(rows, item.values) is not None
    assert by_struct > 100


def test_values_the_struct_refuses_are_left_to_the_record() -> None:
    packer = Batch("ATTITUDE", np.arange(2), {"time_boot_ms": 1}).packer
    # a float for an integer field (the record truncates), a field it does not have, a
    # column of the wrong length, an array field: the record decides (and raises where it does)
    assert packer.pack_rows(2, {"time_boot_ms": 1.5}) is None
    assert packer.pack_rows(2, {"time_boot_ms": np.array([1, 2]), "nope": 1}) is None
    assert packer.pack_rows(2, {"roll": [0.5]}) is None
    assert Batch("BATTERY_STATUS", np.arange(2), {"id": 0}).packer.row_struct is None
    batch = Batch("ATTITUDE", np.arange(2), {"time_boot_ms": 1.5, "roll": np.array([1.0, 2.0])})
    assert batch.payload(1) == batch.raw[1, :int(batch.lengths[1])].tobytes()
    with pytest.raises((TypeError, ValueError, OverflowError)):
        Batch("ATTITUDE", np.arange(2), {"time_boot_ms": 2**40})
    assert packer.pack_rows(2, {"time_boot_ms": 7, "roll": [1.0, 2.0]}) == [
        r[:int(n)].tobytes() for r, n in zip(*packer.pack(2, {"time_boot_ms": 7,
                                                              "roll": [1.0, 2.0]}), strict=True)]


def _said(w: World, steps: int, script: dict[int, Any]) -> list[tuple[int, str, dict[str, Any]]]:
    said = []
    for k in range(steps):
        if k in script:
            script[k](w)
        w.step()
        said += [(i, name, dict(fields)) for i, name, fields in w.drain()]
    return said


@pytest.mark.parametrize("realism", [{}, {"wind_speed_mps": 12.0, "wind_from_deg": 250.0}])
def test_a_small_fleet_says_what_the_vectorised_builders_say(
        realism: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    """A small fleet's schedule and position messages in Python floats are the numpy
    builders' exactly: the same messages in the same order, every field equal (ints and
    floats alike), through take-off, turns, a GPS fault (reported position off the truth),
    a changed stream interval and wind (ground velocity)."""
    def script() -> dict[int, Any]:
        def gps(w: World) -> None:
            w.scene.gps_bad[2] = True
            w.scene.gps_error_xy_m = np.array([[0.0, 0.0], [0.0, 0.0], [31.5, -12.25]])

        def interval(w: World) -> None:
            w.streams.set_interval(1, "GLOBAL_POSITION_INT", 0.07, w.t_s)
        return {100: interval, 200: gps}

    def world() -> World:
        return World(mission_variant(sim={"seed": 5, **realism}), seed=5,
                     wall_epoch_s=1_700_000_000.0)

    small = world()
    assert small.n < telemetry.SCALAR_MAX_VEHICLES
    got = _said(small, 600, script())
    monkeypatch.setattr(telemetry, "SCALAR_MAX_VEHICLES", 0)  # numpy for every fleet
    want = _said(world(), 600, script())
    assert {name for _, name, _ in got} >= set(SCALAR_BUILT)
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a[:2] == b[:2]
        assert a[2].keys() == b[2].keys(), a[1]
        for key in a[2]:
            x, y = a[2][key], b[2][key]
            assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), (
                a[1], key, x, y)


def test_a_small_fleets_tick_conditions_are_the_vectorised_ones(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Climbed and landed, found in Python for a few vehicles, as numpy finds them: every
    combination of mode, ground, and altitude around (and exactly at) the 2 m band, NaN."""
    from sim_link import autopilot

    w = _world("px4", False)
    s = w.state
    rng = np.random.default_rng(11)
    seen: set[tuple[bool, bool]] = set()
    for _ in range(300):
        s.mode[:] = rng.integers(0, 6, s.n)
        s.on_ground[:] = rng.random(s.n) < 0.5
        s.cmd_alt_m[:] = rng.choice([100.0, math.nan], s.n, p=[0.9, 0.1])
        s.alt_m[:] = s.cmd_alt_m - rng.choice([0.0, 1.0, 2.0, 2.0 + 1e-9, 5.0], s.n)
        got = autopilot.tick_conditions(s)
        with monkeypatch.context() as m:
            m.setattr(autopilot, "TICK_SCALAR_MAX", 0)
            want = autopilot.tick_conditions(s)
        assert got == want
        seen.update(zip(*got, strict=True))
        assert all(isinstance(v, bool) for v in got[0] + got[1])
    assert {(True, False), (False, True), (False, False)} <= seen  # each case met


def test_a_small_fleets_stream_schedule_is_the_vectorised_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The small fleet's schedule (only the streams due looked at: each stream's earliest
    due time kept per send mask) says what the numpy schedule says at every step: the same
    streams and vehicles due, the same next due times and earliest, through changed and
    switched-off intervals, a vehicle that stops being sent to and comes back, and stalls."""
    rng = np.random.default_rng(3)
    names = list(telemetry.STREAMS)
    small, vectorised = telemetry.Streams(3, 4.0), telemetry.Streams(3, 4.0)
    send = np.ones(3, dtype=bool)
    t_s = 0.0
    due_counts = 0
    for _ in range(2000):
        t_s += 0.1 if rng.random() > 0.02 else 3.0  # now and then a stall
        if rng.random() < 0.03:
            i, name = int(rng.integers(3)), names[int(rng.integers(len(names)))]
            interval = float(rng.choice([0.0, 0.07, 0.5, 2.0, math.inf]))
            for st in (small, vectorised):
                st.set_interval(i, name, interval, t_s)
        if rng.random() < 0.02:
            send = rng.random(3) < 0.7
        got = small.due(t_s, send)
        with monkeypatch.context() as m:
            m.setattr(telemetry, "SCALAR_MAX_VEHICLES", 0)
            want = vectorised.due(t_s, send)
        assert [(n, idx.tolist()) for n, idx in got] == [(n, idx.tolist()) for n, idx in want]
        assert small.earliest_s == vectorised.earliest_s
        assert np.array_equal(small.next_due_s, vectorised.next_due_s)
        due_counts += len(got)
    assert due_counts > 1000  # the schedule was exercised, not always quiet


def test_a_global_setpoints_unset_fields_and_refusals(monkeypatch: pytest.MonkeyPatch) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT as the autopilot reads it: a NaN or inf field counts as
    unset and masks its axis (x and y, vx and vy as pairs), an absurd speed or a non-global
    frame is refused and counted, an np.float64 reads like a float, and the planning-frame
    position is the same after the origin's frame was kept."""
    from sim_link import autopilot

    w = _world("px4", False)
    ap = w.autopilots[0]

    def msg(**kw: Any) -> Any:
        f: dict[str, Any] = {"time_boot_ms": 0, "target_system": 1, "target_component": 1,
                             "coordinate_frame": 6, "type_mask": 0, "lat_int": 473977000,
                             "lon_int": 85456000, "alt": 120.0, "vx": 1.0, "vy": 2.0,
                             "vz": 0.5, "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0,
                             "yaw_rate": 0.0}
        f.update(kw)
        return mavlink.MAVLink_set_position_target_global_int_message(**f)

    full = ap.parse_global_setpoint(msg())
    assert full is not None and full.type_mask == 0 and (full.vn_mps, full.ve_mps) == (1.0, 2.0)
    again = ap.parse_global_setpoint(msg())  # the kept frame: the same point
    assert again is not None and (again.x_m, again.y_m) == (full.x_m, full.y_m)
    cases = {  # field -> bits masked
        "alt": autopilot.MASK_Z, "vx": autopilot.MASK_VX | autopilot.MASK_VY,
        "vy": autopilot.MASK_VX | autopilot.MASK_VY, "vz": autopilot.MASK_VZ}
    for field, bits in cases.items():
        for bad in (math.nan, math.inf, -math.inf):
            got = ap.parse_global_setpoint(msg(**{field: bad}))
            assert got is not None and got.type_mask == bits, (field, bad)
    only_lat = ap.parse_global_setpoint(msg(type_mask=autopilot.MASK_Y))
    assert only_lat is not None and only_lat.type_mask == autopilot.MASK_X | autopilot.MASK_Y
    assert ap.parse_global_setpoint(msg(vy=np.float64(2.0))) == full
    counted: list[str] = []
    monkeypatch.setattr(w, "count", lambda what, n=1: counted.append(what))
    assert ap.parse_global_setpoint(msg(vz=2e4)) is None
    assert ap.parse_global_setpoint(msg(coordinate_frame=1)) is None  # local NED
    assert counted == ["setpoint_absurd", "setpoint_bad_frame"]
    assert autopilot._num(3) == 3.0 and autopilot._num("x") is None
    assert autopilot._num(math.nan) is None and autopilot._num(-0.0) == 0.0
