"""Regression: the simulator flies and says exactly what it did before the performance work.

Fixed seeds and wall epoch; each scenario drives a :class:`~sim_link.world.World` (no
sockets) for a number of physics steps, with commands at fixed times, and fingerprints:

- the sequence of outbound messages: vehicle index, name, field names and every
  non-float field value (exact, as a sha256 digest);
- per ``NAME.field`` float sums, plain and position-weighted (to 1e-9 relative);
- the final fleet state arrays and the target (to 1e-9);
- the event log kinds and times.

The frozen values were recorded before the performance changes of issue #3. To re-record
(only for an intended behaviour change): ``.venv/bin/python tests/test_sim_regression.py``.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim_link import autopilot as ap
from sim_link.telemetry import STREAMS
from sim_link.testing import command_long, gcs_message, mission_variant
from sim_link.transport import _REQUIRED as _REQ
from sim_link.world import World

STATE_FIELDS = ("x_m", "y_m", "theta_rad", "v_mps", "alt_m", "climb_mps", "turn_rate_radps",
                "on_ground", "alive", "mode", "arrived", "distance_m")
EPOCH = 1_700_000_000.0

Script = dict[int, Callable[[World], None]]


def _fingerprint(w: World, steps: int, script: Script) -> dict[str, Any]:
    h = hashlib.sha256()
    sums: dict[str, float] = {}
    wsums: dict[str, float] = {}
    n_msgs = 0
    for k in range(steps):
        if k in script:
            script[k](w)
        w.step()
        for i, name, fields in w.drain():
            n_msgs += 1
            parts = [str(i), name]
            for key in sorted(fields):
                v = fields[key]
                if isinstance(v, (float, np.floating)):
                    f = float(v)
                    tag = f"{name}.{key}"
                    if math.isfinite(f):
                        sums[tag] = sums.get(tag, 0.0) + f
                        wsums[tag] = wsums.get(tag, 0.0) + f * ((n_msgs % 97) + 1)
                        parts.append(f"{key}=f")
                    else:
                        parts.append(f"{key}={f!r}")
                elif isinstance(v, (bytes, bytearray)):
                    parts.append(f"{key}={bytes(v).hex()}")
                elif isinstance(v, (bool, int, np.integer, np.bool_)):
                    parts.append(f"{key}={int(v)}")
                else:
                    parts.append(f"{key}={type(v).__name__}:{v!r}")
            h.update("|".join(parts).encode() + b"\n")
    s = w.state
    state: dict[str, list[float]] = {}
    for f in STATE_FIELDS:
        a = np.asarray(getattr(s, f), dtype=float)
        # Small fleets in full; a large one as a plain and a weighted sum per array.
        state[f] = ([float(x) for x in a] if a.size <= 8 else
                    [float(a.sum()), float((a * (np.arange(a.size) % 13 + 1)).sum())])
    tg = w.target
    state["target"] = [tg.x_m, tg.y_m, tg.theta_rad, tg.v_mps, float(tg.alive)]
    return {
        "t_s": w.t_s, "messages": n_msgs, "digest": h.hexdigest(), "sums": sums,
        "wsums": wsums, "state": state,
        "events": [(e["t_s"], e["event"], e["sysid"]) for e in w.events],
    }


def _recv(i: int, msg: Any) -> Callable[[World], None]:
    return lambda w: w.receive(i, msg)


def _px4_mixed() -> dict[str, Any]:
    """Paper mission (PX4), weaving target: every guidance mode, streams changed, a loss."""
    w = World(mission_variant(enemy={"motion": "weave"}), seed=7, wall_epoch_s=EPOCH)

    def course(w: World) -> None:
        w.state.command_course(0, math.pi)

    def carrot(w: World) -> None:
        s = w.state
        s.command_carrot(1, float(s.x_m[1]) + 20_000.0, float(s.y_m[1]) - 5_000.0, -0.3,
                         2_000.0)

    def point(w: World) -> None:
        s = w.state
        s.command_point(2, float(s.x_m[2]) - 3_000.0, float(s.y_m[2]) + 8_000.0, 4_000.0, -1.0)
        s.command_speed(2, 350.0)
        s.command_alt(2, 1_500.0)

    def kill(w: World) -> None:
        w.state.alive[1] = False

    script: Script = {
        25: course, 30: carrot, 40: point,
        60: _recv(0, command_long(ap.CMD_SET_MESSAGE_INTERVAL, 32, 40_000, target=1)),
        61: _recv(0, command_long(ap.CMD_SET_MESSAGE_INTERVAL, 74, -1, target=1)),
        62: _recv(1, command_long(ap.CMD_REQUEST_MESSAGE, 148, target=2)),
        63: _recv(2, command_long(ap.CMD_GET_MESSAGE_INTERVAL, 33, target=3)),
        800: _recv(2, command_long(ap.CMD_NAV_LAND, target=3)),
        1200: kill,
        1500: _recv(0, command_long(ap.CMD_NAV_RETURN_TO_LAUNCH, target=1)),
    }
    return _fingerprint(w, 2500, script)


def _ardupilot_ground() -> dict[str, Any]:
    """ArduPlane, first UAV on the ground: arm, take off, climb, hold; GCS heartbeats."""
    m = mission_variant(uavs=[{"start": "ground", "position_km": [0, 0]}, {}, {}])
    w = World(m, flavour="ardupilot", seed=3, wall_epoch_s=EPOCH)
    hb = gcs_message("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0,
                     system_status=4, mavlink_version=3)
    script: Script = {k: _recv(0, hb) for k in range(0, 3000, 25)}
    script[10] = _recv(0, command_long(ap.CMD_COMPONENT_ARM_DISARM, 1.0, target=1))
    script[20] = _recv(0, command_long(ap.CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                                       math.nan, 200.0, target=1))
    script[30] = _recv(1, command_long(ap.CMD_DO_CHANGE_SPEED, 0, 420.0, -1, target=2))
    return _fingerprint(w, 3000, script)


def _paper_plain() -> dict[str, Any]:
    """The paper mission as the benchmark runs it: nothing listening, nothing commanded."""
    w = World(mission_variant(), seed=11, wall_epoch_s=EPOCH)
    return _fingerprint(w, 6000, {})


def _big_fleet() -> dict[str, Any]:
    """The benchmark's 254-vehicle fleet at 50 Hz / 10 Hz for 3 s."""
    def edit(doc: dict[str, Any]) -> None:
        proto = doc["uav"][1]
        uavs = []
        for k in range(254):
            u = dict(proto)
            u.update(name=f"UAV{k + 1}", sysid=k + 1, role="leader" if k == 0 else "wingman",
                     position_km=[(k % 16) * 2.0, (k // 16) * 2.0], formation_offset_m=[0, 0])
            uavs.append(u)
        doc["uav"] = uavs
        doc.setdefault("sim", {}).update(physics_rate_hz=50, telemetry_rate_hz=10)
    from sim_link.testing import PAPER_MISSION
    w = World(mission_variant(PAPER_MISSION, edit), seed=5, wall_epoch_s=EPOCH)

    def turn_some(w: World) -> None:
        for i in range(0, 254, 3):
            w.state.command_course(i, 0.01 * i)
    return _fingerprint(w, 150, {20: turn_some})


SCENARIOS: dict[str, Callable[[], dict[str, Any]]] = {
    "px4_mixed": _px4_mixed, "ardupilot_ground": _ardupilot_ground,
    "paper_plain": _paper_plain, "big_fleet": _big_fleet,
}


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_behaviour_is_unchanged(name: str) -> None:
    want = FROZEN[name]
    got = SCENARIOS[name]()
    assert _close(got["t_s"], want["t_s"])
    assert got["messages"] == want["messages"]
    assert got["events"] == [tuple(e) for e in want["events"]]
    assert got["digest"] == want["digest"]
    for table in ("sums", "wsums"):
        assert set(got[table]) == set(want[table])
        for tag, value in want[table].items():
            assert _close(got[table][tag], value), (table, tag, got[table][tag], value)
    for field, values in want["state"].items():
        assert len(got["state"][field]) == len(values)
        for a, b in zip(got["state"][field], values, strict=True):
            assert _close(a, b), (field, a, b)


def _random_fields(cls: Any, rng: np.random.Generator) -> dict[str, Any]:
    ranges = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
              "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
              "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-(2**63), 2**63 - 1)}
    out: dict[str, Any] = {}
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype in ("float", "double"):
            out[name] = float(rng.normal(0.0, 1e3))
        else:
            lo, hi = ranges[ftype]
            out[name] = lo + int(rng.random() * (hi - lo)) if rng.random() > 0.2 else 0
    return out


def test_fast_encoder_frames_are_pymavlink_frames() -> None:
    from sim_link.transport import Encoder, _Layout, message_class
    rng = np.random.default_rng(1)
    names = [*STREAMS, "COMMAND_ACK", "MESSAGE_INTERVAL", "PARAM_VALUE", "TIMESYNC", "PING"]
    fast_names = [n for n in names if _Layout.of(n) is not None]
    assert {"GLOBAL_POSITION_INT", "ATTITUDE", "HEARTBEAT", "SYS_STATUS"} <= set(fast_names)
    enc = Encoder(42)
    for name in fast_names:
        cls = message_class(name)
        layout = _Layout.of(name)
        assert layout is not None
        for k in range(50):
            fields = _random_fields(cls, rng)
            if k % 3 == 0:  # extension fields left to their defaults
                fields = {f: v for f, v in fields.items() if layout.defaults[f] is _REQ}
            seq = enc.mav.seq
            frame = enc.encode(name, fields)
            enc.mav.seq = seq
            want = cls(**fields).pack(enc.mav)
            enc.mav.seq = (seq + 1) & 0xFF
            assert frame == want, (name, fields)
    # Bad input still goes to pymavlink, which refuses it and is counted.
    assert enc.encode("GLOBAL_POSITION_INT", {"lat": 1}) is None
    assert enc.encode("ATTITUDE", {"time_boot_ms": 0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0,
                                   "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.0,
                                   "bogus": 1}) is None
    assert enc.errors == 2


def _record() -> None:
    import pprint
    frozen = {name: fn() for name, fn in SCENARIOS.items()}
    text = Path(__file__).read_text()
    marker = "# -- frozen values --"
    head = text[: text.rindex(marker) + len(marker)]
    body = "FROZEN: dict[str, Any] = " + pprint.pformat(frozen, width=96, sort_dicts=True)
    body = "\n".join(ln + "  # noqa: E501" if len(ln) > 100 else ln for ln in body.split("\n"))
    Path(__file__).write_text(head + "\n" + body + "\n")


if __name__ == "__main__":
    _record()


# Recorded before the performance changes (issue #3); see the module docstring.
# -- frozen values --
FROZEN: dict[str, Any] = {'ardupilot_ground': {'digest': 'a93f1c929b1f282e5d087b2817d9930622384a36faa9595082522b90c135b77a',  # noqa: E501
                      'events': [],
                      'messages': 6564,
                      'state': {'alive': [1.0, 1.0, 1.0],
                                'alt_m': [198.0, 1000.0, 1000.0],
                                'arrived': [1.0, 1.0, 1.0],
                                'climb_mps': [0.0, 0.0, 0.0],
                                'distance_m': [17132.400000000478,
                                               25248.30000000106,
                                               26999.999999999985],
                                'mode': [2.0, 2.0, 2.0],
                                'on_ground': [0.0, 0.0, 0.0],
                                'target': [27514.004358265083,
                                           27514.004358265083,
                                           3.9269908169872414,
                                           530.0,
                                           1.0],
                                'theta_rad': [3.447324060207835,
                                              2.538496924100767,
                                              2.5576131998232965],
                                'turn_rate_radps': [-0.10166365570012592,
                                                    -0.024776428879747625,
                                                    0.0050304519460919045],
                                'v_mps': [360.0, 420.0, 450.0],
                                'x_m': [6622.794123739048,
                                        -2008.195231405982,
                                        6205.884308768714],
                                'y_m': [-2830.0993852154857,
                                        -5504.530527893936,
                                        -7381.446812833075]},
                      'sums': {'ALTITUDE.altitude_amsl': 218856.0,
                               'ALTITUDE.altitude_local': 129552.0,
                               'ALTITUDE.altitude_monotonic': 218856.0,
                               'ALTITUDE.altitude_relative': 129552.0,
                               'ALTITUDE.altitude_terrain': 129552.0,
                               'ALTITUDE.bottom_clearance': 129552.0,
                               'ATTITUDE.pitch': 6.044477893435153,
                               'ATTITUDE.pitchspeed': 0.0,
                               'ATTITUDE.roll': 1881.1257095093767,
                               'ATTITUDE.rollspeed': 0.0,
                               'ATTITUDE.yaw': 253.13886950588235,
                               'ATTITUDE.yawspeed': 126.54932189635943,
                               'HOME_POSITION.approach_x': 0.0,
                               'HOME_POSITION.approach_y': 0.0,
                               'HOME_POSITION.approach_z': 0.0,
                               'HOME_POSITION.x': 0.0,
                               'HOME_POSITION.y': 91000.0,
                               'HOME_POSITION.z': 0.0,
                               'LOCAL_POSITION_NED.vx': -78084.32413640087,
                               'LOCAL_POSITION_NED.vy': 18802.001358564503,
                               'LOCAL_POSITION_NED.vz': -1000.0,
                               'LOCAL_POSITION_NED.x': -1898131.8185003358,
                               'LOCAL_POSITION_NED.y': 6430005.8840671545,
                               'LOCAL_POSITION_NED.z': -639362.0,
                               'VFR_HUD.airspeed': 139833.00000000012,
                               'VFR_HUD.alt': 434148.0,
                               'VFR_HUD.climb': 400.0,
                               'VFR_HUD.groundspeed': 139833.00000000012},
                      't_s': 60.00000000000378,
                      'wsums': {'ALTITUDE.altitude_amsl': 10579756.0,
                                'ALTITUDE.altitude_local': 6230700.0,
                                'ALTITUDE.altitude_monotonic': 10579756.0,
                                'ALTITUDE.altitude_relative': 6230700.0,
                                'ALTITUDE.altitude_terrain': 6230700.0,
                                'ALTITUDE.bottom_clearance': 6230700.0,
                                'ATTITUDE.pitch': 273.36217236003984,
                                'ATTITUDE.pitchspeed': 0.0,
                                'ATTITUDE.roll': 92051.43903055809,
                                'ATTITUDE.rollspeed': 0.0,
                                'ATTITUDE.yaw': 11255.377534356809,
                                'ATTITUDE.yawspeed': 6193.06144228223,
                                'HOME_POSITION.approach_x': 0.0,
                                'HOME_POSITION.approach_y': 0.0,
                                'HOME_POSITION.approach_z': 0.0,
                                'HOME_POSITION.x': 0.0,
                                'HOME_POSITION.y': 5362000.0,
                                'HOME_POSITION.z': 0.0,
                                'LOCAL_POSITION_NED.vx': -3779854.8653610367,
                                'LOCAL_POSITION_NED.vy': 928148.0017264816,
                                'LOCAL_POSITION_NED.vz': -42500.0,
                                'LOCAL_POSITION_NED.x': -93116373.04649436,
                                'LOCAL_POSITION_NED.y': 315561001.32395446,
                                'LOCAL_POSITION_NED.z': -31516362.0,
                                'VFR_HUD.airspeed': 6915906.000000005,
                                'VFR_HUD.alt': 21477730.0,
                                'VFR_HUD.climb': 18100.0,
                                'VFR_HUD.groundspeed': 6915906.000000005}},
 'big_fleet': {'digest': 'f62fe501d4616254bd6da4ef03f5a7116a37e96aaec978d929f197a2db9c49dd',
               'events': [],
               'messages': 30734,
               'state': {'alive': [254.0, 1757.0],
                         'alt_m': [254000.0, 1757000.0],
                         'arrived': [254.0, 1757.0],
                         'climb_mps': [0.0, 0.0],
                         'distance_m': [342900.00000000163, 2371950.000000011],
                         'mode': [423.0, 2924.0],
                         'on_ground': [0.0, 0.0],
                         'target': [48875.700217913254,
                                    48875.700217913254,
                                    3.9269908169872414,
                                    530.0,
                                    1.0],
                         'theta_rad': [249.7231730961442, 1728.045478332068],
                         'turn_rate_radps': [16.14518314899299, 111.8134345435583],
                         'v_mps': [114300.0, 790650.0],
                         'x_m': [3997861.017336739, 27542825.908550207],
                         'y_m': [4044742.2377227526, 28097639.119939614]},
               'sums': {'ALTITUDE.altitude_amsl': 1511808.0,
                        'ALTITUDE.altitude_local': 1016000.0,
                        'ALTITUDE.altitude_monotonic': 1511808.0,
                        'ALTITUDE.altitude_relative': 1016000.0,
                        'ALTITUDE.altitude_terrain': 1016000.0,
                        'ALTITUDE.bottom_clearance': 1016000.0,
                        'ATTITUDE.pitch': 0.0,
                        'ATTITUDE.pitchspeed': 0.0,
                        'ATTITUDE.roll': -8417.157109903948,
                        'ATTITUDE.rollspeed': 0.0,
                        'ATTITUDE.yaw': 5381.7304623073005,
                        'ATTITUDE.yawspeed': -522.9787442905258,
                        'HOME_POSITION.approach_x': 0.0,
                        'HOME_POSITION.approach_y': 0.0,
                        'HOME_POSITION.approach_z': 0.0,
                        'HOME_POSITION.x': 3780000.0,
                        'HOME_POSITION.y': 3782000.0,
                        'HOME_POSITION.z': 0.0,
                        'LOCAL_POSITION_NED.vx': 1412130.7265723834,
                        'LOCAL_POSITION_NED.vy': 1150063.9798421948,
                        'LOCAL_POSITION_NED.vz': 0.0,
                        'LOCAL_POSITION_NED.x': 62549903.33588306,
                        'LOCAL_POSITION_NED.y': 62306442.90800261,
                        'LOCAL_POSITION_NED.z': -4064000.0,
                        'VFR_HUD.airspeed': 800100.0,
                        'VFR_HUD.alt': 2645664.0,
                        'VFR_HUD.climb': 0.0,
                        'VFR_HUD.groundspeed': 800100.0},
               't_s': 3.000000000000002,
               'wsums': {'ALTITUDE.altitude_amsl': 71537088.0,
                         'ALTITUDE.altitude_local': 48076000.0,
                         'ALTITUDE.altitude_monotonic': 71537088.0,
                         'ALTITUDE.altitude_relative': 48076000.0,
                         'ALTITUDE.altitude_terrain': 48076000.0,
                         'ALTITUDE.bottom_clearance': 48076000.0,
                         'ATTITUDE.pitch': 0.0,
                         'ATTITUDE.pitchspeed': 0.0,
                         'ATTITUDE.roll': -413035.77034155576,
                         'ATTITUDE.rollspeed': 0.0,
                         'ATTITUDE.yaw': 264367.9698108869,
                         'ATTITUDE.yawspeed': -25633.785712349363,
                         'HOME_POSITION.approach_x': 0.0,
                         'HOME_POSITION.approach_y': 0.0,
                         'HOME_POSITION.approach_z': 0.0,
                         'HOME_POSITION.x': 188958000.0,
                         'HOME_POSITION.y': 191594000.0,
                         'HOME_POSITION.z': 0.0,
                         'LOCAL_POSITION_NED.vx': 69143512.71015963,
                         'LOCAL_POSITION_NED.vy': 56295496.3876402,
                         'LOCAL_POSITION_NED.vz': 0.0,
                         'LOCAL_POSITION_NED.x': 3059921707.897235,
                         'LOCAL_POSITION_NED.y': 3046502214.073615,
                         'LOCAL_POSITION_NED.z': -198978000.0,
                         'VFR_HUD.airspeed': 39922650.0,
                         'VFR_HUD.alt': 132010896.0,
                         'VFR_HUD.climb': 0.0,
                         'VFR_HUD.groundspeed': 39922650.0}},
 'paper_plain': {'digest': '8545b451894a56b9538e7e9d73619383a1b34583c7a4f073d4c96e27937f0e79',
                 'events': [(107.16, 'enemy_lock', 1),
                            (108.96, 'enemy_missed', 1),
                            (110.98, 'enemy_missed', 1),
                            (112.0, 'enemy_lock_lost', 1),
                            (112.16, 'enemy_lock', 2)],
                 'messages': 13079,
                 'state': {'alive': [1.0, 1.0, 1.0],
                           'alt_m': [1000.0, 1000.0, 1000.0],
                           'arrived': [1.0, 1.0, 1.0],
                           'climb_mps': [0.0, 0.0, 0.0],
                           'distance_m': [54000.0, 54000.0, 54000.00000000001],
                           'mode': [2.0, 2.0, 2.0],
                           'on_ground': [0.0, 0.0, 0.0],
                           'target': [5028.008716530551,
                                      5028.008716530551,
                                      3.9269908169872414,
                                      530.0,
                                      1.0],
                           'theta_rad': [2.8649809783942053,
                                         2.86498097839421,
                                         2.864980978394213],
                           'turn_rate_radps': [0.07390750524253753,
                                               0.0739075052425353,
                                               0.07390750524253438],
                           'v_mps': [450.0, 450.0, 450.0],
                           'x_m': [1667.156433176491, 1667.1564331764778, 8667.156433176473],
                           'y_m': [10855.826571728723, 5855.826571728728, 5855.826571728731]},
                 'sums': {'ALTITUDE.altitude_amsl': 540144.0,
                          'ALTITUDE.altitude_local': 363000.0,
                          'ALTITUDE.altitude_monotonic': 540144.0,
                          'ALTITUDE.altitude_relative': 363000.0,
                          'ALTITUDE.altitude_terrain': 363000.0,
                          'ALTITUDE.bottom_clearance': 363000.0,
                          'ATTITUDE.pitch': 0.0,
                          'ATTITUDE.pitchspeed': 0.0,
                          'ATTITUDE.roll': -4318.30659525469,
                          'ATTITUDE.rollspeed': 0.0,
                          'ATTITUDE.yaw': 813.0599009988896,
                          'ATTITUDE.yawspeed': -251.11745391814574,
                          'HOME_POSITION.approach_x': 0.0,
                          'HOME_POSITION.approach_y': 0.0,
                          'HOME_POSITION.approach_z': 0.0,
                          'HOME_POSITION.x': 125000.0,
                          'HOME_POSITION.y': 175000.0,
                          'HOME_POSITION.z': 0.0,
                          'LOCAL_POSITION_NED.vx': 88468.40901625942,
                          'LOCAL_POSITION_NED.vy': 24721.885846142595,
                          'LOCAL_POSITION_NED.vz': 0.0,
                          'LOCAL_POSITION_NED.x': 6178282.66341996,
                          'LOCAL_POSITION_NED.y': 1686418.3122751345,
                          'LOCAL_POSITION_NED.z': -1803000.0,
                          'VFR_HUD.airspeed': 325350.0,
                          'VFR_HUD.alt': 1075824.0,
                          'VFR_HUD.climb': 0.0,
                          'VFR_HUD.groundspeed': 325350.0},
                 't_s': 119.99999999999326,
                 'wsums': {'ALTITUDE.altitude_amsl': 26310816.0,
                           'ALTITUDE.altitude_local': 17682000.0,
                           'ALTITUDE.altitude_monotonic': 26310816.0,
                           'ALTITUDE.altitude_relative': 17682000.0,
                           'ALTITUDE.altitude_terrain': 17682000.0,
                           'ALTITUDE.bottom_clearance': 17682000.0,
                           'ATTITUDE.pitch': 0.0,
                           'ATTITUDE.pitchspeed': 0.0,
                           'ATTITUDE.roll': -212001.31329701006,
                           'ATTITUDE.rollspeed': 0.0,
                           'ATTITUDE.yaw': 41494.32831756006,
                           'ATTITUDE.yawspeed': -12345.902405055669,
                           'HOME_POSITION.approach_x': 0.0,
                           'HOME_POSITION.approach_y': 0.0,
                           'HOME_POSITION.approach_z': 0.0,
                           'HOME_POSITION.x': 6185000.0,
                           'HOME_POSITION.y': 9009000.0,
                           'HOME_POSITION.z': 0.0,
                           'LOCAL_POSITION_NED.vx': 4243916.513809318,
                           'LOCAL_POSITION_NED.vy': 1071745.6904276668,
                           'LOCAL_POSITION_NED.vz': 0.0,
                           'LOCAL_POSITION_NED.x': 304965289.1861561,
                           'LOCAL_POSITION_NED.y': 82496498.04567891,
                           'LOCAL_POSITION_NED.z': -88470000.0,
                           'VFR_HUD.airspeed': 15833700.0,
                           'VFR_HUD.alt': 52356768.0,
                           'VFR_HUD.climb': 0.0,
                           'VFR_HUD.groundspeed': 15833700.0}},
 'px4_mixed': {'digest': '6721b729ddd43530c93f5b99745f55036e82121d5bc1c93ea5b952374bafcfa2',
               'events': [],
               'messages': 5419,
               'state': {'alive': [1.0, 0.0, 1.0],
                         'alt_m': [1000.0, 1000.0, 0.0],
                         'arrived': [0.0, 1.0, 0.0],
                         'climb_mps': [0.0, 0.0, 0.0],
                         'distance_m': [22499.999999999996, 10800.0, 16167.751999999984],
                         'mode': [2.0, 3.0, 5.0],
                         'on_ground': [0.0, 0.0, 1.0],
                         'target': [49705.13705463406,
                                    25920.553090982266,
                                    4.257299956757119,
                                    530.0,
                                    1.0],
                         'theta_rad': [4.75774161111052, 5.846933911586137, 2.340888884544089],
                         'turn_rate_radps': [0.08133092456010074, 0.0, 0.0],
                         'v_mps': [450.0, 450.0, 237.29999999999762],
                         'x_m': [-9957.658280100864, 9802.398513403543, 341.05922945668163],
                         'y_m': [8682.786833328957, 36.62967101910395, 12653.07724440889]},
               'sums': {'ALTITUDE.altitude_amsl': 181596.6120918789,
                        'ALTITUDE.altitude_local': 119620.61209187911,
                        'ALTITUDE.altitude_monotonic': 181596.6120918789,
                        'ALTITUDE.altitude_relative': 119620.61209187911,
                        'ALTITUDE.altitude_terrain': 119620.61209187911,
                        'ALTITUDE.bottom_clearance': 119620.61209187911,
                        'ATTITUDE.pitch': -36.05065988760647,
                        'ATTITUDE.pitchspeed': 0.0,
                        'ATTITUDE.roll': -652.3562179032037,
                        'ATTITUDE.rollspeed': 0.0,
                        'ATTITUDE.yaw': -448.1501572672348,
                        'ATTITUDE.yawspeed': -43.3017090464889,
                        'HOME_POSITION.approach_x': 0.0,
                        'HOME_POSITION.approach_y': 0.0,
                        'HOME_POSITION.approach_z': 0.0,
                        'HOME_POSITION.x': 55000.0,
                        'HOME_POSITION.y': 77000.0,
                        'HOME_POSITION.z': 0.0,
                        'LOCAL_POSITION_NED.vx': 147888.90054988838,
                        'LOCAL_POSITION_NED.vy': -239678.32442537454,
                        'LOCAL_POSITION_NED.vz': 5019.239751648713,
                        'LOCAL_POSITION_NED.x': 16023625.950779686,
                        'LOCAL_POSITION_NED.y': -2164753.197438706,
                        'LOCAL_POSITION_NED.z': -1565081.7691797502,
                        'VFR_HUD.airspeed': 56524.19999999996,
                        'VFR_HUD.alt': 214888.98937606195,
                        'VFR_HUD.climb': -1962.0867721337243,
                        'VFR_HUD.groundspeed': 56524.19999999996},
               't_s': 50.00000000000222,
               'wsums': {'ALTITUDE.altitude_amsl': 8886837.03328698,
                         'ALTITUDE.altitude_local': 5879781.03328698,
                         'ALTITUDE.altitude_monotonic': 8886837.03328698,
                         'ALTITUDE.altitude_relative': 5879781.03328698,
                         'ALTITUDE.altitude_terrain': 5879781.03328698,
                         'ALTITUDE.bottom_clearance': 5879781.03328698,
                         'ATTITUDE.pitch': -1821.3515545580346,
                         'ATTITUDE.pitchspeed': 0.0,
                         'ATTITUDE.roll': -32056.47283813619,
                         'ATTITUDE.rollspeed': 0.0,
                         'ATTITUDE.yaw': -22685.503691259015,
                         'ATTITUDE.yawspeed': -2123.5593159020536,
                         'HOME_POSITION.approach_x': 0.0,
                         'HOME_POSITION.approach_y': 0.0,
                         'HOME_POSITION.approach_z': 0.0,
                         'HOME_POSITION.x': 2550000.0,
                         'HOME_POSITION.y': 3682000.0,
                         'HOME_POSITION.z': 0.0,
                         'LOCAL_POSITION_NED.vx': 7337887.798365938,
                         'LOCAL_POSITION_NED.vy': -11894466.668450186,
                         'LOCAL_POSITION_NED.vz': 258337.5044319235,
                         'LOCAL_POSITION_NED.x': 788887666.6359689,
                         'LOCAL_POSITION_NED.y': -104735333.99034144,
                         'LOCAL_POSITION_NED.z': -76964298.31879945,
                         'VFR_HUD.airspeed': 2817064.5999999978,
                         'VFR_HUD.alt': 10762066.18361718,
                         'VFR_HUD.climb': -104468.00013930592,
                         'VFR_HUD.groundspeed': 2817064.5999999978}}}
