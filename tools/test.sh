#!/usr/bin/env bash
# The whole test suite, as `make test` and CI run it. Installs the broker the MQTT tests
# need when it is missing (Debian's mosquitto; needs root or sudo). pytest's "no tests
# ran" (exit 5) counts as a failure: a green run must have tested something.
set -u
cd "$(dirname "$0")/.."
BIN=${VENV:-.venv}/bin

if ! command -v mosquitto >/dev/null 2>&1 && [ ! -x /usr/sbin/mosquitto ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  echo "tools/test.sh: installing mosquitto for the MQTT tests" >&2
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq &&
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mosquitto mosquitto-clients \
    || { echo "tools/test.sh: could not install mosquitto" >&2; exit 1; }
fi

# The slowest tests are printed every time: the suite has a time budget (10 minutes on two
# loaded cores), and this is where it goes.
"$BIN/pytest" --durations=15 "$@"
status=$?
if [ "$status" -eq 5 ]; then
  echo "tools/test.sh: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit "$status"
