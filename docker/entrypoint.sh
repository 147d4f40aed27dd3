#!/bin/sh
# Container entrypoint: apply a network impairment if asked, then run the command as the unprivileged user.
#
#   NETEM        tc netem arguments, e.g. "delay 250ms loss 10%" (unset: no impairment)
#   NETEM_DEV    interface to impair (default eth0)
#
# Impairing needs root and CAP_NET_ADMIN (compose: `user: root`, `cap_add: [NET_ADMIN]`); the command itself then
# runs as $GRIDSWARM_USER (default gridswarm) with no capabilities. A netem that cannot be applied stops the
# container (exit 3) rather than run an unimpaired experiment that claims to be impaired.
set -eu

if [ -n "${NETEM:-}" ]; then
    dev="${NETEM_DEV:-eth0}"
    # shellcheck disable=SC2086  # NETEM is a list of tc arguments
    if ! said=$(tc qdisc replace dev "$dev" root netem $NETEM 2>&1); then
        echo "entrypoint: cannot apply netem '$NETEM' on $dev: $said" >&2
        echo "entrypoint: it needs root, cap_add: [NET_ADMIN] and the kernel's sch_netem" >&2
        exit 3
    fi
    echo "entrypoint: netem '$NETEM' on $dev" >&2
fi

user="${GRIDSWARM_USER:-gridswarm}"
if [ "$(id -u)" = 0 ] && id -u "$user" >/dev/null 2>&1; then
    exec setpriv --reuid="$(id -u "$user")" --regid="$(id -g "$user")" --init-groups --inh-caps=-all --bounding-set=-all -- "$@"
fi
exec "$@"
