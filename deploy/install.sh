#!/usr/bin/env bash
# Installs aadc on the companion computer: binary, service user, systemd unit, udev rule and a
# starting configuration. Run as root on the vehicle's computer, from a checkout or an unpacked
# release (this script's folder holds the deploy files).
#   deploy/install.sh --autopilot px4|ardupilot [--bin PATH] [--root DIR]
# --bin   the aadc binary to install (default: target/aarch64-unknown-linux-gnu/release/aadc,
#         else target/release/aadc, relative to the repo root)
# --root  install under DIR instead of / (a staging tree for packaging or a check): the files
#         are placed, but no user is created and systemd/udev are not touched.
# An existing /etc/aadc/aadc.toml is never overwritten. The service is enabled, not started:
# start it (`systemctl start aadc`) once the vehicle is wired, propellers off (deploy/README.md).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
autopilot=""
bin=""
root=""
usage() { sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
while [ $# -gt 0 ]; do
  case "$1" in
    --autopilot) autopilot=${2:?--autopilot needs px4 or ardupilot}; shift 2 ;;
    --bin) bin=${2:?--bin needs a path}; shift 2 ;;
    --root) root=${2:?--root needs a directory}; shift 2 ;;
    -h|--help) usage 0 ;;
    *) echo "install.sh: unknown argument '$1'" >&2; usage 2 >&2 ;;
  esac
done
case "$autopilot" in
  px4|ardupilot) ;;
  *) echo "install.sh: --autopilot px4 or --autopilot ardupilot is required" >&2; exit 2 ;;
esac
if [ -z "$bin" ]; then
  for candidate in "$repo/target/aarch64-unknown-linux-gnu/release/aadc" "$repo/target/release/aadc"; do
    if [ -x "$candidate" ]; then bin=$candidate; break; fi
  done
fi
[ -n "$bin" ] && [ -x "$bin" ] || { echo "install.sh: no aadc binary found; pass --bin PATH" >&2; exit 1; }
live=0
if [ -z "$root" ]; then
  live=1
  [ "$(id -u)" = 0 ] || { echo "install.sh: run as root (or with --root DIR to stage)" >&2; exit 1; }
fi

say() { printf 'install.sh: %s\n' "$*"; }
install -d "$root/usr/local/bin" "$root/etc/aadc" "$root/etc/systemd/system" "$root/etc/udev/rules.d"
install -m 0755 "$bin" "$root/usr/local/bin/aadc"
say "binary -> /usr/local/bin/aadc"
# The unit names the Debian package's /usr/bin/aadc; this script installs to /usr/local/bin.
sed 's#^ExecStart=/usr/bin/aadc #ExecStart=/usr/local/bin/aadc #' "$here/aadc.service" >"$root/etc/systemd/system/aadc.service"
chmod 0644 "$root/etc/systemd/system/aadc.service"
grep -q '^ExecStart=/usr/local/bin/aadc ' "$root/etc/systemd/system/aadc.service" ||
  { echo "install.sh: could not point aadc.service at /usr/local/bin/aadc" >&2; exit 1; }
install -m 0644 "$here/99-aadc-u2d2.rules" "$root/etc/udev/rules.d/99-aadc-u2d2.rules"
if [ -e "$root/etc/aadc/aadc.toml" ]; then
  say "kept the existing /etc/aadc/aadc.toml"
else
  install -m 0640 "$here/$autopilot.toml" "$root/etc/aadc/aadc.toml"
  say "configuration for $autopilot -> /etc/aadc/aadc.toml (edit [vehicle] and [arm] for your airframe)"
fi

if [ "$live" = 1 ]; then
  if ! id aadc >/dev/null 2>&1; then
    useradd --system --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin \
      --groups dialout aadc
    say "created system user aadc (group dialout)"
  else
    usermod -a -G dialout aadc
  fi
  chgrp aadc /etc/aadc/aadc.toml
  udevadm control --reload
  udevadm trigger --subsystem-match=tty --subsystem-match=usb-serial --action=add
  systemctl daemon-reload
  systemctl enable aadc.service
  say "checking the configuration:"
  /usr/local/bin/aadc config --config /etc/aadc/aadc.toml >/dev/null
  say "done. Next: wire the vehicle (propellers off), then 'aadc doctor --config /etc/aadc/aadc.toml',"
  say "then 'systemctl start aadc' and 'journalctl -u aadc -f'."
else
  say "staged under $root (no user, udev or systemd changes)"
fi
