#!/usr/bin/env bash
# Install wearaid as a systemd service on the wearable (Debian), from this source tree.
#
#   sudo deploy/install.sh            # install or upgrade, enable the service
#   sudo deploy/install.sh --start    # ... and (re)start it now
#   DRY_RUN=1 deploy/install.sh       # print what would be done, change nothing
#
# Creates the static system user `wearaid` (groups audio, dialout, video), a virtual
# environment under /opt/wearaid/venv with wearaid in it, the shipped configs under
# /opt/wearaid/config, /etc/wearaid/wearaid.yaml (kept if it exists: it is the tuned one), the
# udev rules (/dev/wearaid-belt, /dev/wearaid-eyepiece) and the unit, then enables it.
# Environment: PREFIX (/opt/wearaid), ETC_DIR (/etc/wearaid), PYTHON (python3),
# BELT_USB_ID and EYEPIECE_USB_ID (vendor:product, to override the rules' ids).
set -euo pipefail

SRC=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=deploy/common.sh
. "$SRC/deploy/common.sh"
PYTHON=${PYTHON:-python3}
START=0
for arg in "$@"; do
  case "$arg" in
    --start) START=1 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown option '$arg' (expected --start or --help)" >&2; exit 2 ;;
  esac
done

require_root install.sh

echo "install.sh: system packages" >&2
run apt-get install -y --no-install-recommends python3-venv python3-dev gcc libasound2-dev \
  libasound2-plugins alsa-utils espeak-ng

echo "install.sh: user $SERVICE_USER" >&2
if ! id -u "$SERVICE_USER" >/dev/null 2>&1; then
  run useradd --system --user-group --home-dir /var/lib/wearaid --no-create-home \
    --shell /usr/sbin/nologin --comment "wearaid mobility aid" "$SERVICE_USER"
fi
run usermod --append --groups audio,dialout,video "$SERVICE_USER"

echo "install.sh: virtual environment in $PREFIX/venv" >&2
run install -d -m 0755 "$PREFIX"
if [ ! -x "$PREFIX/venv/bin/python" ]; then
  run "$PYTHON" -m venv "$PREFIX/venv"
fi
run "$PREFIX/venv/bin/python" -m pip install --quiet --upgrade pip
run "$PREFIX/venv/bin/python" -m pip install --quiet "$SRC"
run rm -rf "$PREFIX/config"
run cp -r "$SRC/config" "$PREFIX/config"
run install -m 0644 "$SRC/README.md" "$PREFIX/README.md"

echo "install.sh: the planar detector's kernels, compiled into the service's cache" >&2
# (the daemon would otherwise compile them on its first start: half a minute or more)
run install -d -m 0750 -o "$SERVICE_USER" -g "$SERVICE_USER" /var/cache/wearaid \
  /var/cache/wearaid/numba
run runuser -u "$SERVICE_USER" -- env NUMBA_CACHE_DIR=/var/cache/wearaid/numba \
  HOME=/var/lib/wearaid "$PREFIX/venv/bin/python" -m wearaid.planes.warmup

echo "install.sh: configuration in $ETC_DIR" >&2
run install -d -m 0755 "$ETC_DIR"
if [ -e "$ETC_DIR/wearaid.yaml" ]; then
  echo "install.sh: keeping the existing $ETC_DIR/wearaid.yaml" >&2
elif [ "$DRY_RUN" = 1 ]; then
  echo "+ write $ETC_DIR/wearaid.yaml (extends $PREFIX/config/default.yaml)" >&2
else
  cat > "$ETC_DIR/wearaid.yaml" <<YAML
# The wearable's settings: every key of $PREFIX/config/default.yaml may be overridden here.
# Check an edit with: $PREFIX/venv/bin/wearaid config check $ETC_DIR/wearaid.yaml
# Apply it without a restart: systemctl reload wearaid
extends: $PREFIX/config/default.yaml

camera:
  opencv:
    source: /dev/wearaid-eyepiece
YAML
  chmod 0644 "$ETC_DIR/wearaid.yaml"
fi
if [ ! -e "$ETC_DIR/calibration.yaml" ]; then
  echo "install.sh: no $ETC_DIR/calibration.yaml yet: run 'wearaid calibrate' for this eyepiece" >&2
fi

echo "install.sh: udev rules" >&2
rules=$(cat "$SRC/deploy/99-wearaid.rules")
if [ -n "${BELT_USB_ID:-}" ]; then
  rules=$(sed -E "/wearaid-belt/ s/idVendor}==\"[0-9a-f]+\", ATTRS\{idProduct}==\"[0-9a-f]+\"/idVendor}==\"${BELT_USB_ID%%:*}\", ATTRS{idProduct}==\"${BELT_USB_ID##*:}\"/" <<<"$rules")
fi
if [ -n "${EYEPIECE_USB_ID:-}" ]; then
  rules=$(sed -E "/wearaid-eyepiece/ s/idVendor}==\"[0-9a-f]+\", ATTRS\{idProduct}==\"[0-9a-f]+\"/idVendor}==\"${EYEPIECE_USB_ID%%:*}\", ATTRS{idProduct}==\"${EYEPIECE_USB_ID##*:}\"/" <<<"$rules")
fi
if [ "$DRY_RUN" = 1 ]; then
  echo "+ write $RULES_DIR/99-wearaid.rules" >&2
else
  printf '%s\n' "$rules" > "$RULES_DIR/99-wearaid.rules"
fi
run udevadm control --reload-rules
run udevadm trigger --subsystem-match=tty --subsystem-match=video4linux

echo "install.sh: the service" >&2
run install -m 0644 "$SRC/deploy/wearaid.service" "$UNIT_DIR/wearaid.service"
run systemctl daemon-reload
run systemctl enable wearaid.service
if [ "$START" = 1 ]; then
  run systemctl restart wearaid.service
fi
echo "install.sh: done. Start: systemctl start wearaid; logs: journalctl -u wearaid -f" >&2
