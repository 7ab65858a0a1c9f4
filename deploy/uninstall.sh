#!/usr/bin/env bash
# Remove what deploy/install.sh installed.
#
#   sudo deploy/uninstall.sh           # keep /etc/wearaid (the tuned config) and the user
#   sudo deploy/uninstall.sh --purge   # also remove /etc/wearaid, /var/lib/wearaid and the user
#   DRY_RUN=1 deploy/uninstall.sh      # print what would be done
set -euo pipefail

# shellcheck source=deploy/common.sh
. "$(dirname "$0")/common.sh"
PURGE=0
for arg in "$@"; do
  case "$arg" in
    --purge) PURGE=1 ;;
    -h|--help) sed -n '2,7p' "$0"; exit 0 ;;
    *) echo "uninstall.sh: unknown option '$arg' (expected --purge or --help)" >&2; exit 2 ;;
  esac
done

require_root uninstall.sh

if [ -e "$UNIT_DIR/wearaid.service" ]; then
  # `|| true`: a service that is already stopped or was never enabled is fine here.
  run systemctl disable --now wearaid.service || true
  run rm -f "$UNIT_DIR/wearaid.service"
  run systemctl daemon-reload
fi
if [ -e "$RULES_DIR/99-wearaid.rules" ]; then
  run rm -f "$RULES_DIR/99-wearaid.rules"
  run udevadm control --reload-rules
fi
run rm -rf "$PREFIX"
if [ "$PURGE" = 1 ]; then
  run rm -rf "$ETC_DIR" /var/lib/wearaid /var/cache/wearaid
  if id -u "$SERVICE_USER" >/dev/null 2>&1; then
    run userdel "$SERVICE_USER"
  fi
else
  echo "uninstall.sh: kept $ETC_DIR and the user $SERVICE_USER (--purge removes them)" >&2
fi
echo "uninstall.sh: done" >&2
