#!/bin/sh
# coturn for vvcast, with time-limited credentials (TURN REST: use-auth-secret): the vvcast server mints one per
# session from a secret that only the two services share, through a volume that holds nothing else
# ($VVCAST_TURN_SECRET_FILE, default /turn-secret/secret; made on first start by whichever service starts first).
#
# turnserver_conf.py (beside this file) writes the whole configuration, secret included, to $VVCAST_TURN_CONFIG_FILE (mode 0600, on
# the container's tmpfs) and coturn reads it from there: nothing secret is on coturn's command line. Its
# settings (ports, realm, quotas, which peers a relay may reach) are VVCAST_TURN_* variables, listed in
# turnserver_conf.py and docs/docker.md. Extra arguments are passed to turnserver.
set -eu
log() { echo "turn-entrypoint: $*" >&2; }
die() { echo "turn-entrypoint: ERROR: $*" >&2; exit 2; }

[ -z "${VVCAST_TURN_PASSWORD:-}" ] && [ -z "${VVCAST_TURN_USER:-}" ] \
  || die "VVCAST_TURN_USER/VVCAST_TURN_PASSWORD are gone: the relay takes only time-limited credentials, minted per session by the vvcast service (docs/docker.md)"
conf=${VVCAST_TURN_CONFIG_FILE:-/tmp/turnserver.conf}
umask 077
python3 "$(dirname "$0")/turnserver_conf.py" --out "$conf" || exit $?
exec turnserver -c "$conf" "$@"
