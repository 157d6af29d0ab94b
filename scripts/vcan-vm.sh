#!/usr/bin/env bash
# Run the real-SocketCAN test suite (pytest -m vcan tests/vcan) against a kernel vcan0 (and
# vcan1, both CAN FD capable).
#
#   scripts/vcan-vm.sh [pytest args...]
#
# If the host already has a vcan0, pytest runs directly with the project venv.
# Otherwise a small VM is booted with virtme-ng (software emulation, 9p root = the host
# filesystem, read-only), vcan0 is created inside it and pytest runs there; pytest's exit
# code becomes this script's exit code.  Missing pieces are installed first (apt packages
# only if missing, virtme-ng into the project venv only if missing); no stdin is needed.
#
# Environment knobs (all optional):
#   VCAN_VM_TIMEOUT   seconds for the whole VM run            (default 1800)
#   VCAN_VM_MEMORY    guest memory, qemu -m syntax             (default 1G)
#   VCAN_VM_CPUS      guest CPU count                          (default 2)
#   VCAN_VM_KERNEL    kernel image to boot                     (default: see pick_kernel)
#   VCAN_VM_FORCE=1   boot the VM even if the host has vcan0
#   VCAN_VM_KVM=1     use KVM instead of software emulation (hangs on some hosts)
#   VENV              project virtualenv                       (default <repo>/.venv)
# Exit codes: pytest's own; 124 = VM timed out; 2 = setup error (one-line message on stderr).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$REPO/.venv}"
PY="$VENV/bin/python"
VM_TIMEOUT="${VCAN_VM_TIMEOUT:-1800}"
VM_MEMORY="${VCAN_VM_MEMORY:-1G}"
VM_CPUS="${VCAN_VM_CPUS:-2}"

log() { echo "vcan-vm: $*" >&2; }
die() { echo "vcan-vm: error: $*" >&2; exit 2; }

ensure_venv() {
    if [ ! -x "$PY" ] || ! "$PY" -c 'import can, pytest' >/dev/null 2>&1; then
        log "project venv missing or incomplete; creating it (make .venv/.installed)"
        if ! command -v make >/dev/null 2>&1 || ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
            apt_install make python3-venv
        fi
        make -C "$REPO" VENV="$VENV" "$VENV/.installed" </dev/null >&2 \
            || die "could not create the project venv at $VENV"
    fi
}

# --- installing what is missing ----------------------------------------------------------
APT_UPDATED=0
apt_install() {  # apt_install pkg...  (only called with packages that are missing)
    command -v apt-get >/dev/null 2>&1 || die "missing $*, and no apt-get to install it"
    local sudo=()
    if [ "$(id -u)" != 0 ]; then
        command -v sudo >/dev/null 2>&1 || die "missing $*; run as root (or install sudo)"
        sudo=(sudo -n)
    fi
    if [ "$APT_UPDATED" = 0 ]; then
        log "apt-get update"
        "${sudo[@]}" apt-get update -q </dev/null >&2 || die "apt-get update failed"
        APT_UPDATED=1
    fi
    log "apt-get install $*"
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q --no-install-recommends "$@" \
        </dev/null >&2 || die "apt-get install $* failed"
}

dpkg_installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }

# A kernel is usable when its image is readable and its module tree has vcan.
kernel_ok() {
    local img="$1" ver
    ver="${img#/boot/vmlinuz-}"
    [ -r "$img" ] && compgen -G "/lib/modules/$ver/kernel/drivers/net/can/vcan.ko*" >/dev/null
}

# Prefer the running kernel's image, then the newest /boot/vmlinuz-* that has vcan.
pick_kernel() {
    if [ -n "${VCAN_VM_KERNEL:-}" ]; then
        [ -r "$VCAN_VM_KERNEL" ] || die "VCAN_VM_KERNEL=$VCAN_VM_KERNEL is not readable"
        echo "$VCAN_VM_KERNEL"; return 0
    fi
    local img
    if kernel_ok "/boot/vmlinuz-$(uname -r)"; then echo "/boot/vmlinuz-$(uname -r)"; return 0; fi
    for img in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -rV); do
        if kernel_ok "$img"; then echo "$img"; return 0; fi
    done
    return 1
}

# --- host already has vcan0: no VM needed ------------------------------------------------
host_has_vcan0() {
    [ -e /sys/class/net/vcan0 ] || { command -v ip >/dev/null 2>&1 && ip link show vcan0 >/dev/null 2>&1; }
}

if [ "${VCAN_VM_FORCE:-0}" != 1 ] && host_has_vcan0; then
    ensure_venv
    log "host has vcan0; running the vcan tests directly (no VM)"
    cd "$REPO"
    export SMCD_VCAN_REQUIRED=1
    exec "$PY" -m pytest -m vcan tests/vcan -v "$@"
fi

missing=()
command -v qemu-system-x86_64 >/dev/null 2>&1 || missing+=(qemu-system-x86)
# virtme-ng copies busybox into the initramfs as is: it must be the static build.
dpkg_installed busybox-static || command -v busybox-static busybox.static >/dev/null 2>&1 \
    || missing+=(busybox-static)
command -v ip >/dev/null 2>&1 || missing+=(iproute2)
pick_kernel >/dev/null || missing+=(linux-image-amd64)   # brings kmod (modprobe) too
if ! command -v modprobe >/dev/null 2>&1 && [[ " ${missing[*]} " != *" linux-image-amd64 "* ]]; then
    missing+=(kmod)
fi
if [ "${#missing[@]}" -gt 0 ]; then apt_install "${missing[@]}"; fi

ensure_venv
if [ ! -x "$VENV/bin/vng" ]; then
    log "installing virtme-ng into $VENV"
    "$PY" -m pip install -q virtme-ng </dev/null >&2 || die "pip install virtme-ng failed"
fi

KERNEL="$(pick_kernel)" || die "no /boot/vmlinuz-* with a vcan module (install linux-image-amd64)"
log "kernel: $KERNEL"

# --- the VM run --------------------------------------------------------------------------
# The guest sees the host filesystem read-only over 9p at the same paths, so the venv and
# repo work unchanged.  RW is the only writable share: the guest script and the rc file.
RW="$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm.XXXXXX")"
trap 'rm -rf "$RW"' EXIT

pytest_args=""
for a in "$@"; do pytest_args+=" $(printf '%q' "$a")"; done

cat >"$RW/guest.sh" <<EOF
# Runs inside the VM as root.  Writes pytest's exit code to $RW/rc.
rc=3
SECONDS=0
trap 'echo \$rc > $(printf '%q' "$RW/rc")' EXIT
guest_die() { echo "vcan-vm(guest): error: \$*" >&2; exit; }
modprobe vcan || guest_die "modprobe vcan failed (kernel \$(uname -r))"
# vcan0 carries CAN FD (mtu 72, CANFD_MTU) as well as classical frames; vcan1 is the second
# bus of the several-buses test
for dev in vcan0 vcan1; do
    ip link add dev \$dev type vcan || guest_die "ip link add \$dev failed"
    ip link set \$dev mtu 72 || guest_die "ip link set \$dev mtu 72 (CAN FD) failed"
    ip link set up \$dev || guest_die "ip link set up \$dev failed"
done
echo "vcan-vm(guest): kernel \$(uname -r), guest uptime \$(cut -d' ' -f1 /proc/uptime)s; ip -details link show vcan0:"
ip -details link show vcan0
cd $(printf '%q' "$REPO") || guest_die "repo not visible in the guest"
export SMCD_VCAN_REQUIRED=1 PYTHONDONTWRITEBYTECODE=1 PATH=$(printf '%q' "$VENV/bin"):\$PATH
# The 9p root is read-only: keep hypothesis' example database in the writable share.
export HYPOTHESIS_STORAGE_DIRECTORY=$(printf '%q' "$RW/hypothesis")
$(printf '%q' "$PY") -m pytest -p no:cacheprovider -m vcan tests/vcan -v$pytest_args
rc=\$?
echo "vcan-vm(guest): pytest exit code \$rc after \${SECONDS}s (guest uptime \$(cut -d' ' -f1 /proc/uptime)s)"
EOF

export PATH="$VENV/bin:$PATH"   # vng calls virtme-run from the same venv
kvm_flag=(--disable-kvm)        # KVM hangs on some hosts; software emulation always works
if [ "${VCAN_VM_KVM:-0}" = 1 ]; then kvm_flag=(); fi
log "booting VM (${kvm_flag[*]:-kvm}, ${VM_MEMORY} RAM, ${VM_CPUS} CPUs, timeout ${VM_TIMEOUT}s)"
start=$(date +%s)
# Piped through cat: with stdout redirected straight to a file, the guest console output
# overwrites the file from offset 0 (lost log lines); a pipe keeps the log intact.
set +e
timeout -k 15 "$VM_TIMEOUT" vng "${kvm_flag[@]}" --force-9p --run "$KERNEL" --user root \
    --memory "$VM_MEMORY" --cpus "$VM_CPUS" --rwdir "$RW" \
    --exec "bash $RW/guest.sh" </dev/null 2>&1 | cat
vng_rc=${PIPESTATUS[0]}
set -e
elapsed=$(( $(date +%s) - start ))

if [ -s "$RW/rc" ]; then
    rc="$(tr -dc '0-9' <"$RW/rc")"
    log "VM finished in ${elapsed}s; pytest exit code ${rc:-?}"
    exit "${rc:-2}"
fi
if [ "$vng_rc" = 124 ] || [ "$vng_rc" = 137 ]; then
    log "error: VM run timed out after ${VM_TIMEOUT}s (VCAN_VM_TIMEOUT) without a result"
    exit 124
fi
log "error: VM exited (vng rc=$vng_rc) after ${elapsed}s without reporting pytest's exit code"
exit 2
