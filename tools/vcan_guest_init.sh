#!/bin/sh
# PID 1 of the user-mode-Linux guest started by tools/vcan_run.py.
#
# The host copies this file into a fresh job directory JOBDIR as JOBDIR/init and boots the UML
# kernel with init=JOBDIR/init; the guest's root file system is the host's "/" (hostfs), so JOBDIR
# is the same path on both sides.  The host has written into JOBDIR:
#   guest.conf   shell assignments: SSMP_MODROOT (root of the trimmed module tree, for
#                modprobe -d), SSMP_VCAN_OPTS (vcan module options, may be empty),
#                SSMP_LINKS (vcan links to create, e.g. "vcan0 vcan1")
#   job.sh       the job: exported environment, cd to the caller's cwd, exec of the command
#   stdout.fifo, stderr.fifo   FIFOs; inside the guest they are guest-local pipes
# This script writes:
#   guest.log    its own diagnostics (never mixed into the job's output)
#   exit_code    the job's exit status, one decimal line; absent if the job never ran
# The job's stdout/stderr leave the guest on the UML consoles tty2/tty3 (host fds 3 and 4 of
# linux.uml), with output post-processing off so that the bytes arrive unchanged.
#
# PID 1 must never exit (that panics the kernel): everything runs inside main, and the script
# ends in "halt -f" with fall-backs that cannot return.

PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export PATH
JOBDIR=${0%/*}

log() {
    printf 'vcan-guest: %s\n' "$*" >&2
}

setup_filesystems() {
    mount -t proc proc /proc || return 1
    mount -t sysfs sysfs /sys || return 1
    # The UML kernel mounts its own devtmpfs on /dev (guest-local), which lacks these.
    mkdir -p /dev/pts /dev/shm
    mount -t devpts -o newinstance,ptmxmode=0666 devpts /dev/pts || log "devpts mount failed"
    mount -t tmpfs -o mode=1777 tmpfs /dev/shm || log "tmpfs /dev/shm mount failed"
    [ -e /dev/fd ] || ln -s /proc/self/fd /dev/fd || log "cannot link /dev/fd"
    for n in 0:stdin 1:stdout 2:stderr; do
        [ -e "/dev/${n#*:}" ] || ln -s "/proc/self/fd/${n%%:*}" "/dev/${n#*:}"
    done
    # Guest-local device nodes for the job's output consoles (a tmpfs mounted only in the guest).
    mount -t tmpfs -o mode=0700 tmpfs "$JOBDIR/gdev" || return 1
    mknod "$JOBDIR/gdev/tty2" c 4 2 || return 1
    mknod "$JOBDIR/gdev/tty3" c 4 3 || return 1
    stty -F "$JOBDIR/gdev/tty2" -opost || return 1
    stty -F "$JOBDIR/gdev/tty3" -opost || return 1
}

setup_can() {
    modprobe -C /dev/null -d "$SSMP_MODROOT" -a can can-raw can-bcm can-gw vxcan || return 1
    # shellcheck disable=SC2086  # SSMP_VCAN_OPTS is a list of module options
    modprobe -C /dev/null -d "$SSMP_MODROOT" vcan $SSMP_VCAN_OPTS || return 1
    # Kernel module autoload (e.g. sch_netem for tc, can-j1939 sockets) through the same tree.
    helper="$JOBDIR/gdev/modprobe"
    printf '#!/bin/sh\nexec modprobe -C /dev/null -d %s "$@"\n' "'$SSMP_MODROOT'" >"$helper" &&
        chmod 0755 "$helper" && echo "$helper" >/proc/sys/kernel/modprobe ||
        log "module autoload helper not installed"
    ip link set lo up || return 1
    for link in $SSMP_LINKS; do
        ip link add "$link" type vcan || return 1
        ip link set "$link" up || return 1
    done
}

run_job() {
    out_dev="$JOBDIR/gdev/tty2"
    err_dev="$JOBDIR/gdev/tty3"
    cat "$JOBDIR/stdout.fifo" >"$out_dev" &
    out_pid=$!
    cat "$JOBDIR/stderr.fifo" >"$err_dev" &
    err_pid=$!
    # Opened before the job starts, so the status can be written whatever the job does to the
    # file system or its cwd.
    exec 9>"$JOBDIR/exit_code"
    env -i /bin/sh "$JOBDIR/job.sh" </dev/null >"$JOBDIR/stdout.fifo" 2>"$JOBDIR/stderr.fifo" 9>&-
    status=$?
    printf '%s\n' "$status" >&9
    exec 9>&-
    # A background process of the job may keep a FIFO open: give the forwarders 5 s to drain.
    ( sleep 5; kill "$out_pid" "$err_pid" 2>/dev/null ) &
    guard_pid=$!
    wait "$out_pid" "$err_pid"
    kill "$guard_pid" 2>/dev/null
    # tcsetattr(TCSADRAIN) waits until the consoles have handed every byte to the host.
    stty -F "$out_dev" -opost
    stty -F "$err_dev" -opost
}

main() {
    if ! . "$JOBDIR/guest.conf"; then
        log "cannot read $JOBDIR/guest.conf"
        return
    fi
    if ! setup_filesystems; then
        log "setup failed: file systems / console devices"
        return
    fi
    if ! setup_can; then
        log "setup failed: CAN modules or vcan links (module root $SSMP_MODROOT)"
        return
    fi
    log "ready"
    run_job
    log "job finished with status $status"
}

main </dev/null >>"$JOBDIR/guest.log" 2>&1
sync
halt -f >/dev/null 2>&1
echo o >/proc/sysrq-trigger 2>/dev/null
while :; do
    sleep 3600
done
