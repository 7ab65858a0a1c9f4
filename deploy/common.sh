# Shared by deploy/install.sh and deploy/uninstall.sh (sourced, not run): where wearaid goes,
# the dry-run wrapper and the root check. Every path can be overridden from the environment.
PREFIX=${PREFIX:-/opt/wearaid}
ETC_DIR=${ETC_DIR:-/etc/wearaid}
UNIT_DIR=${UNIT_DIR:-/etc/systemd/system}
RULES_DIR=${RULES_DIR:-/etc/udev/rules.d}
SERVICE_USER=wearaid
DRY_RUN=${DRY_RUN:-0}

# Print a step, and run it unless DRY_RUN=1.
run() {
  echo "+ $*" >&2
  if [ "$DRY_RUN" != 1 ]; then "$@"; fi
}

# Stop unless root (a dry run needs no privileges). $1: the script's name for the message.
require_root() {
  if [ "$DRY_RUN" != 1 ] && [ "$(id -u)" -ne 0 ]; then
    echo "$1: run as root (sudo), or with DRY_RUN=1 to see the steps" >&2
    exit 1
  fi
}
