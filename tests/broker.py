"""A private mosquitto on a free loopback port, for tests that use the MQTT bus."""

from __future__ import annotations

import contextlib
import getpass
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from sim_link.testing import kill_group

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"


@dataclass
class Broker:
    host: str
    port: int
    folder: Path
    process: subprocess.Popen[bytes] | None = None
    password_file: Path | None = None

    def url(self, user: str | None = None, password: str | None = None) -> str:
        auth = f"{user}:{password}@" if user else ""
        return f"mqtt://{auth}{self.host}:{self.port}"

    def start(self) -> None:
        # Run as whoever runs the tests (as root, mosquitto would drop to a user that cannot
        # read the test's private folder).
        lines = [f"listener {self.port} {self.host}", "persistence false",
                 f"user {getpass.getuser()}",
                 f"log_dest file {self.folder / 'mosquitto.log'}"]
        if self.password_file is not None:
            lines += ["allow_anonymous false", f"password_file {self.password_file}"]
        else:
            lines.append("allow_anonymous true")
        conf = self.folder / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        self.process = subprocess.Popen([MOSQUITTO, "-c", str(conf)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                        start_new_session=True)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                err = self.process.stderr.read().decode() if self.process.stderr else ""
                raise RuntimeError(f"mosquitto exited: {err}")
            with contextlib.suppress(OSError), socket.create_connection(
                    (self.host, self.port), timeout=0.2):
                return
            time.sleep(0.05)
        self.stop()
        raise RuntimeError("mosquitto did not start listening within 10 s")

    def stop(self) -> None:
        if self.process is not None:
            kill_group(self.process)
            if self.process.stderr is not None:
                self.process.stderr.close()
        self.process = None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def running_broker(folder: Path, users: dict[str, str] | None = None) -> Iterator[Broker]:
    broker = Broker("127.0.0.1", free_port(), folder)
    if users:
        broker.password_file = folder / "passwords"
        broker.password_file.write_text("")
        for user, password in users.items():
            subprocess.run(["mosquitto_passwd", "-b", str(broker.password_file), user,
                            password], check=True, capture_output=True, timeout=30)
    broker.start()
    try:
        yield broker
    finally:
        broker.stop()
