"""MAVLink 2 signing, the same on both sides: the key, the signature check, the timestamps.

``occupy run`` (the ground station) and ``occupy sim`` (the bundled fleet) both use this
module, so one ``--signing-key`` value gives both the same key and the same rules:

* **The key** (:func:`signing_key`): exactly 64 hex digits are the raw 32-byte key; any other
  text is a passphrase, hashed with SHA-256 (pymavlink's and MAVProxy's habit).
* **The check** (:class:`SignatureCheck`): a frame is accepted when it is signed, its
  signature is right (checked *before* its timestamp is believed, so a forged frame cannot
  move a stream's clock), and its timestamp is newer than the last one of its stream
  ``(link_id, sysid, compid)``; a stream never seen must be at most one minute behind our
  clock. Every rejection is counted by reason: ``unsigned``, ``bad_signature``, ``replay``,
  ``stale``.
* **Timestamps that survive a restart** (:class:`SigningState`): the last timestamp we sent
  and the last one of every stream we accepted are kept per key (never the key itself: a
  fingerprint names the file) in the user's state directory, so after a restart we send above
  what the other side has already seen (QGroundControl's known gap: a restarted GCS whose
  clock is behind its last run is refused), and a frame captured before the restart and
  replayed after it is still refused.

The state directory is ``$OCCUPY_STATE_DIR``, else ``$XDG_STATE_HOME/gcs-occupy``, else
``~/.local/state/gcs-occupy``. A state file that cannot be read or written is logged and
signing goes on with wall-clock timestamps (the MAVLink default).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import struct
import tempfile
import time
import weakref
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SIGNING_EPOCH_S = 1420070400
"""2015-01-01 UTC: MAVLink 2 signing timestamps count 10 us units from here."""
TICKS_PER_S = 100_000
NEW_STREAM_MAX_BEHIND_S = 60.0
"""A stream never seen before is accepted at most this far behind our clock (the spec's
one minute)."""
SAVE_EVERY_S = 5.0
"""Wall seconds between two writes of the state file while timestamps move."""
SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
HEX_KEY_DIGITS = 64

REJECT_REASONS = ("unsigned", "bad_signature", "replay", "stale")

Stream = tuple[int, int, int]  # (link_id, sysid, compid)


def signing_key(text: str | bytes) -> bytes:
    """The 32-byte signing key: exactly 64 hex digits are the key itself, any other text a
    passphrase (SHA-256 of its UTF-8). ``bytes`` of length 32 are a key already."""
    if isinstance(text, bytes):
        return text if len(text) == 32 else hashlib.sha256(text).digest()
    if len(text) == HEX_KEY_DIGITS:
        with contextlib.suppress(ValueError):
            return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def key_id(key: bytes) -> str:
    """A fingerprint naming the key (a hash of it, never the key)."""
    return hashlib.sha256(b"gcs-occupy signing state\0" + key).hexdigest()[:16]


def timestamp_now() -> int:
    """The signing clock now: 10 us units since 2015-01-01."""
    return int((time.time() - SIGNING_EPOCH_S) * TICKS_PER_S)


def state_dir() -> Path:
    """Where the signing state lives (see the module doc)."""
    explicit = os.environ.get("OCCUPY_STATE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_STATE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".local" / "state"
    return base / "gcs-occupy"


class SigningState:
    """The persistent timestamps of one key and one role (``gcs`` or ``fleet``).

    ``rx`` holds the last accepted timestamp of every stream; ``tx`` the highest timestamp
    we have signed with (read from the registered pymavlink signing objects when saving).
    """

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.tx = 0
        self.rx: dict[Stream, int] = {}
        self.save_errors = 0
        self._signers: weakref.WeakSet[Any] = weakref.WeakSet()
        self._dirty = False
        self._saved_wall = time.monotonic()
        if path is not None:
            self._load()

    @classmethod
    def for_key(cls, key: bytes, role: str, directory: Path | None = None) -> SigningState:
        folder = state_dir() if directory is None else directory
        return cls(folder / f"signing-{role}-{key_id(key)}.json")

    def _read(self) -> tuple[int, dict[Stream, int]]:
        if self.path is None or not self.path.exists():
            return 0, {}
        try:
            data = json.loads(self.path.read_text())
            tx = int(data.get("tx", 0))
            rx = {_stream(k): int(v) for k, v in dict(data.get("rx", {})).items()}
        except (OSError, ValueError, TypeError, AttributeError) as exc:
            log.warning("signing state %s unreadable (%s): starting from the clock",
                        self.path, exc)
            return 0, {}
        return tx, rx

    def _load(self) -> None:
        self.tx, self.rx = self._read()

    def start_timestamp(self) -> int:
        """The first timestamp to sign with: above the clock and above the last run's."""
        return max(timestamp_now(), self.tx + 1)

    def register(self, signing: Any) -> None:
        """Start a pymavlink ``MAVLinkSigning`` above the last run; its timestamp is saved."""
        signing.timestamp = max(int(signing.timestamp), self.start_timestamp())
        self._signers.add(signing)
        self._dirty = True

    def accepted(self, stream: Stream, stamp: int) -> None:
        self.rx[stream] = stamp
        self._dirty = True

    def maybe_save(self) -> None:
        """Save if something moved and the last save is ``SAVE_EVERY_S`` old."""
        if self._dirty and time.monotonic() - self._saved_wall >= SAVE_EVERY_S:
            self.save()

    def save(self) -> None:
        """Merge with the file (another process may share the key) and write atomically."""
        self._saved_wall = time.monotonic()
        for signing in list(self._signers):
            self.tx = max(self.tx, int(signing.timestamp))
        if self.path is None:
            return
        tx, rx = self._read()
        self.tx = max(self.tx, tx)
        for stream, stamp in rx.items():
            if stamp > self.rx.get(stream, -1):
                self.rx[stream] = stamp
        body = json.dumps({"tx": self.tx, "rx": {",".join(map(str, k)): v
                                                  for k, v in sorted(self.rx.items())}})
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=self.path.name + ".")
            with os.fdopen(fd, "w") as fh:
                fh.write(body)
            os.replace(tmp, self.path)
            self._dirty = False
        except OSError as exc:
            self.save_errors += 1
            if self.save_errors <= 3:
                log.warning("cannot save the signing state %s: %s", self.path, exc)


def _stream(text: str) -> Stream:
    a, b, c = (int(x) for x in text.split(","))
    return a, b, c


_SHARED: dict[tuple[str, str, Path], SigningState] = {}


def shared_state(key: bytes, role: str) -> SigningState:
    """One :class:`SigningState` per key and role in this process (every encoder and
    receiver of the bundled fleet shares it)."""
    folder = state_dir()
    slot = (role, key_id(key), folder)
    state = _SHARED.get(slot)
    if state is None:
        state = _SHARED[slot] = SigningState.for_key(key, role, folder)
    return state


def forget_shared_states() -> None:
    """Drop the in-process states (what a restart does; for tests)."""
    _SHARED.clear()


_STAMP = struct.Struct("<IH")


class SignatureCheck:
    """Accepts or refuses received frames for one key; ``counts`` by outcome."""

    def __init__(self, key: bytes, state: SigningState) -> None:
        self.key = key
        self.state = state
        self.counts = dict.fromkeys(("ok", *REJECT_REASONS), 0)

    def check(self, buf: bytes, incompat_flags: int, sysid: int, compid: int) -> str:
        """``"ok"`` or the reason for refusing the frame ``buf`` (header to signature)."""
        verdict = self._verdict(buf, incompat_flags, sysid, compid)
        self.counts[verdict] += 1
        return verdict

    def _verdict(self, buf: bytes, incompat_flags: int, sysid: int, compid: int) -> str:
        if not incompat_flags & SIGNED_FLAG or len(buf) < SIGNATURE_LEN + 12:
            return "unsigned"
        if hashlib.sha256(self.key + buf[:-6]).digest()[:6] != buf[-6:]:
            return "bad_signature"
        lo, hi = _STAMP.unpack_from(buf, len(buf) - 12)
        stamp = lo | (hi << 32)
        stream = (buf[-SIGNATURE_LEN], sysid, compid)
        last = self.state.rx.get(stream)
        if last is not None and stamp <= last:
            return "replay"
        if last is None and stamp + NEW_STREAM_MAX_BEHIND_S * TICKS_PER_S < timestamp_now():
            return "stale"
        self.state.accepted(stream, stamp)
        return "ok"
