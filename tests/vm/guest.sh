#!/bin/sh
# Runs inside the test VM as its first process (PID 1), on the host's root file system over
# 9p (see tests/vm/init). Reads the command from the kernel command line's tiremu.out=DIR
# (DIR/cmd.sh, written by tests/vm/vm.py), runs it and leaves its exit status in
# DIR/status, then powers the VM off.
OUT=
for arg in $(cat /proc/cmdline); do
    case "$arg" in
        tiremu.out=*) OUT="${arg#tiremu.out=}" ;;
    esac
done
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export HOME=/root LANG=C.UTF-8 TERM=dumb TIREMU_IN_VM=1
# Scratch space on tmpfs, but not over /tmp: the checkout under test (and DIR) may be there
# (CI clones into any folder). TMPDIR points the tests' temporary files at it.
mount -t tmpfs -o mode=755 tmpfs /run
mkdir -p /run/tiremu-tmp && chmod 1777 /run/tiremu-tmp
export TMPDIR=/run/tiremu-tmp
mkdir -p /dev/shm /dev/pts && mount -t tmpfs -o mode=1777 tmpfs /dev/shm
mount -t devpts devpts /dev/pts 2>/dev/null
ip link set lo up
hostname tiremu-vm
status=1
if [ -n "$OUT" ] && [ -f "$OUT/cmd.sh" ]; then
    /bin/sh "$OUT/cmd.sh" </dev/null
    status=$?
else
    echo "tiremu-vm: no command (tiremu.out=$OUT)"
fi
[ -n "$OUT" ] && echo "$status" > "$OUT/status"
sync
echo o > /proc/sysrq-trigger
# PID 1 must not exit (a kernel panic) before the power-off completes
while :; do sleep 5 2>/dev/null || :; done
