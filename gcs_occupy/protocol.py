"""The vocabulary both sides of the bundled fleet's link share: outcomes, loss causes,
referee judgements, and the lockstep and judgement messages on the wire.

Pure constants, no I/O: ``sim_link`` (the fleet and its referee) and the ground station
import this module and nothing of each other.

Lockstep (``occupy sim --lockstep``; the default of ``occupy run`` against the bundled fleet)
rides on NAMED_VALUE_INT, a common MAVLink message every tool logs and none acts on:

* the **grant**, from the ground station (system 255): ``name = "LS_GRANT"``,
  ``time_boot_ms`` = the mission time (ms) the fleet may advance to, ``value`` = the grant's
  sequence number. Grants are absolute, so a repeated one is harmless.
* the **step mark**, from the fleet on every link after everything the step produced:
  ``name = "LS_DONE"``, ``time_boot_ms`` = the mission time reached, ``value`` = the last grant
  seen. Sent from the first vehicle's system on that link, component
  :data:`REFEREE_COMPID`.

Judgements travel the same way, from the vehicle concerned with component
:data:`REFEREE_COMPID`: ``name`` from :data:`JUDGEMENT_WIRE`, ``time_boot_ms`` = when,
``value`` = the range in metres where one applies (else 0). The referee's STATUSTEXT stays
for people; the ground station believes only these.
"""

from __future__ import annotations

from enum import StrEnum

REFEREE_COMPID = 25
"""MAV_COMP_ID_USER1: the fleet's referee and lockstep control plane."""

GRANT_NAME = "LS_GRANT"
DONE_NAME = "LS_DONE"

LOCKSTEP_IDLE_EXIT_S = 30.0
"""A lockstepped fleet with no new grant for this many wall seconds exits by itself."""

LOCKSTEP_BEACON_S = 0.5
"""While paused, the fleet repeats its last step mark this often (wall seconds), and the
ground station its last grant, so a lost datagram never stalls the pair."""


class Outcome(StrEnum):
    """How a run ended (model-spec 6.1)."""

    TARGET_DESTROYED = "target_destroyed"
    FLEET_LOST = "fleet_lost"
    TARGET_ESCAPED = "target_escaped"
    MISSILES_SPENT = "missiles_spent"
    TIMEOUT = "timeout"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"


class LossCause(StrEnum):
    """Why a UAV was lost (model-spec 6.1)."""

    SHOT_DOWN = "shot_down"
    FAILURE = "failure"
    LINK_LOST = "link_lost"
    COLLISION = "collision"


class Judgement(StrEnum):
    """What the referee decided; the value is the fleet log's ``event`` field."""

    TARGET_DESTROYED = "target_destroyed"
    RELEASE_MISSED = "release_missed"
    RELEASE_OUT_OF_RANGE = "release_out_of_range"
    RELEASE_OFF_BORESIGHT = "release_off_boresight"
    RELEASE_EMPTY = "release_empty"
    RELEASE_NO_TARGET = "release_no_target"
    RELEASE_IGNORED = "release_ignored"
    ENEMY_LOCK = "enemy_lock"
    ENEMY_LOCK_LOST = "enemy_lock_lost"
    ENEMY_MISSED = "enemy_missed"
    UAV_DESTROYED = "uav_destroyed"
    VEHICLE_FAILURE = "vehicle_failure"


JUDGEMENT_WIRE: dict[Judgement, str] = {
    Judgement.TARGET_DESTROYED: "J_KILL",
    Judgement.RELEASE_MISSED: "J_MISS",
    Judgement.RELEASE_OUT_OF_RANGE: "J_MISS_RNG",
    Judgement.RELEASE_OFF_BORESIGHT: "J_MISS_OBS",
    Judgement.RELEASE_EMPTY: "J_EMPTY",
    Judgement.RELEASE_NO_TARGET: "J_NO_TGT",
    Judgement.RELEASE_IGNORED: "J_IGNORED",
    Judgement.ENEMY_LOCK: "J_LOCK",
    Judgement.ENEMY_LOCK_LOST: "J_UNLOCK",
    Judgement.ENEMY_MISSED: "J_EMISS",
    Judgement.UAV_DESTROYED: "J_DOWN",
    Judgement.VEHICLE_FAILURE: "J_FAIL",
}
"""NAMED_VALUE_INT names (at most 10 characters) of each judgement."""

JUDGEMENT_BY_WIRE: dict[str, Judgement] = {v: k for k, v in JUDGEMENT_WIRE.items()}

RELEASE_RESULTS: dict[Judgement, bool] = {
    Judgement.TARGET_DESTROYED: True,
    Judgement.RELEASE_MISSED: False,
    Judgement.RELEASE_OUT_OF_RANGE: False,
    Judgement.RELEASE_OFF_BORESIGHT: False,
    Judgement.RELEASE_EMPTY: False,
    Judgement.RELEASE_NO_TARGET: False,
    Judgement.RELEASE_IGNORED: False,
}
"""The judgements that answer a release, and whether it hit."""

LOSS_BY_JUDGEMENT: dict[Judgement, LossCause] = {
    Judgement.UAV_DESTROYED: LossCause.SHOT_DOWN,
    Judgement.VEHICLE_FAILURE: LossCause.FAILURE,
}
