"""sim_link: the bundled SITL fleet — MAVLink vehicles real clients take for autopilots.

Layout (each a small contract):

- :mod:`sim_link.physics`: fleet state and the fixed-wing ``step(dt)`` (model-spec 5.1).
- :mod:`sim_link.autopilot`: PX4 and ArduPlane emulation (modes, commands, params,
  setpoints), one object per vehicle.
- :mod:`sim_link.target`, :mod:`sim_link.referee`: the enemy aircraft and the judge.
- :mod:`sim_link.faults`: packet loss, latency, link cuts, failures, GPS faults.
- :mod:`sim_link.telemetry`: packet builders (state -> messages as data) and streams.
- :mod:`sim_link.scene`: physics, target, referee and vehicle faults, MAVLink-free
  (``Scene.step``): what the in-process runner flies too.
- :mod:`sim_link.world`: the scene wrapped in autopilots and telemetry, socket-free
  (``World.step``).
- :mod:`sim_link.transport`: encoding, UDP/TCP/shared links, signing, input hygiene.
- :mod:`sim_link.fleet`: the asyncio runner; :func:`sim_link.fleet.run_fleet`.
- :mod:`sim_link.testing`: helpers for tests (free ports, subprocess fleet, GCS client).
- :mod:`sim_link.cli`: ``occupy sim MISSION`` / ``python -m sim_link MISSION``.

Python API for tests::

    async with run_fleet(mission_or_path, ports=[...], speedup=5.0) as fleet: ...
    with fleet_process(mission_path, ports=[...], speedup=5.0) as proc: proc.endpoints
    world = World(mission); world.step(); world.receive(i, msg); world.drain()
"""

from .fleet import Endpoint, FleetRunner, run_fleet
from .world import World

__all__ = ["Endpoint", "FleetRunner", "World", "run_fleet"]
