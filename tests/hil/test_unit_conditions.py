"""The daemon in the systemd unit's own conditions records into the state directory.

systemd/rtctl.service gives the daemon working directory ``/``, ``ProtectSystem=strict`` (all of
the filesystem read-only but its ``StateDirectory=`` and ``RuntimeDirectory=``), a private
writable ``/tmp`` (``PrivateTmp``) and the environment systemd sets (``STATE_DIRECTORY``,
``RUNTIME_DIRECTORY``, ``INVOCATION_ID``, ``NOTIFY_SOCKET``, a ``HOME`` it cannot use).  Here the
same is made with a private mount namespace (``unshare --mount``; ``--map-root-user`` when not
root): the mounts holding /, the repo and the interpreter are remounted read-only, a fresh tmpfs
covers /tmp, and two temporary directories are bound in, writable, as the state and the runtime
directory.  (``ProtectHome`` is not imitated: a test machine's interpreter may live under /root.)
Then ``rtctl run --dry-run`` (no tracker) against ``rtctl sim krc4`` on loopback, a separate
process outside the namespace: it must come up (READY=1), refuse a path outside its paths folder,
take one an operator put in ``<state>/paths``, answer the robot, exit 0 on SIGTERM and leave its
recording, and nothing else, in the state directory.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from rtctl.api import call
from rtctl.recording import load_recording
from rtctl.testing.plugin import HilCell, shared_machine_cell

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "thesis-cut.path"

# Inside the namespace, before the daemon: make the unit's filesystem, check it is one, then exec
# the daemon from / with nothing of the caller's environment (exec keeps the pid: SIGTERM reaches it).
SETUP = r"""
set -eu
mount --make-rprivate /
# PrivateTmp's fresh /tmp covers what lies under it: stage what the daemon needs on a tmpfs first,
# the test's directories, and the checkout and its interpreter when they live under /tmp (a
# fresh clone in a temporary directory), where an installed unit's never would.
mount -t tmpfs -o mode=0700 stage /mnt
keep="$STATE $RUNTIME $CONF $NOTIFYDIR"
for p in "$REPO" "$PREFIX"; do case "$p" in /tmp/*) keep="$keep $p" ;; esac; done
i=0; for p in $keep; do i=$((i + 1)); mkdir "/mnt/$i"; mount --bind "$p" "/mnt/$i"; done
mount -t tmpfs -o mode=1777 privatetmp /tmp
i=0; for p in $keep; do i=$((i + 1)); mkdir -p "$p"; mount --bind "/mnt/$i" "$p"; done
umount -R /mnt
targets=$(for p in / "$REPO" "$PREFIX"; do findmnt -no TARGET -T "$p"; done | sort -u)
# ProtectSystem=strict: everything read-only but the state and the runtime directory.
for t in $targets "$CONF" "$NOTIFYDIR"; do mount -o remount,bind,ro "$t"; done
for p in "$REPO" "$PREFIX" "$CONF"; do
    if touch "$p/.rtctl-ro-probe" 2>/dev/null; then
        rm -f "$p/.rtctl-ro-probe"; echo "setup: $p is writable" >&2; exit 97
    fi
done
if test -e "$HOSTONLY"; then echo "setup: the host's /tmp shows through" >&2; exit 97; fi
touch "$STATE/.probe" "$RUNTIME/.probe" /tmp/.probe && rm "$STATE/.probe" "$RUNTIME/.probe" /tmp/.probe
cd /
exec env -i PATH=/usr/local/bin:/usr/bin:/bin LANG=C.UTF-8 HOME=/nonexistent USER=rtctl \
    STATE_DIRECTORY="$STATE" RUNTIME_DIRECTORY="$RUNTIME" CONFIGURATION_DIRECTORY="$CONF" \
    INVOCATION_ID=0123456789abcdef0123456789abcdef NOTIFY_SOCKET="$NOTIFYDIR/notify" \
    "$PYTHON" -m rtctl.cli run --config "$CONF/rtctl.toml" --dry-run --feed-scale 5 --max-seconds 120
"""


def unshare_argv() -> list[str]:
    """``unshare`` for a private mount namespace in which mounts may be remounted read-only."""
    exe = shutil.which("unshare")
    if exe is None:
        pytest.skip("unshare (util-linux) is not installed: cannot make the unit's read-only filesystem")
    argv = [exe, "--mount"] if os.geteuid() == 0 else [exe, "--mount", "--map-root-user"]
    probe = subprocess.run(
        [*argv, "sh", "-c", "mount --make-rprivate / && mount -o remount,bind,ro /"],
        capture_output=True,
        text=True,
        timeout=10,
    )
    if probe.returncode != 0:
        pytest.skip(f"no read-only mount namespace here ({' '.join(argv)}): {probe.stderr.strip()}")
    return argv


@pytest.fixture
def unit_dirs(tmp_path: Path) -> Iterator[dict[str, Path]]:
    dirs = {k: tmp_path / k for k in ("state", "runtime", "conf", "notify")}
    for d in dirs.values():
        d.mkdir(mode=0o750)
    yield dirs


def api(sock: Path, cmd: str, **args: Any) -> dict[str, Any]:
    return asyncio.run(call(sock, cmd, timeout_s=5.0, **args))


def wait_for(what: str, done: Callable[[], Any], proc: subprocess.Popen[bytes], log: Path, s: float) -> Any:
    deadline = time.monotonic() + s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(
                f"daemon exited ({proc.returncode}) before {what}:\n{log.read_text()[-3000:]}"
            )
        try:
            got = done()
        except (OSError, ValueError):
            got = None
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"no {what} after {s} s:\n{log.read_text()[-3000:]}")


def test_the_daemon_as_the_unit_starts_it_records_under_the_state_directory(
    rtctl_cell: Callable[..., HilCell], unit_dirs: dict[str, Path], tmp_path: Path
) -> None:
    argv = unshare_argv()
    cell = rtctl_cell(*shared_machine_cell(), tracker=False)
    state, runtime, conf = unit_dirs["state"], unit_dirs["runtime"], unit_dirs["conf"]
    # The cell's config as an integrator writes it: no directory and no socket key, the defaults
    # must land in the unit's directories.
    (conf / "rtctl.toml").write_text(f'[rsi]\nlisten_port = {cell.rsi_port}\n\n[tracker]\nbackend = "none"\n')
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify_path = unit_dirs["notify"] / "notify"
    notify.bind(str(notify_path))
    notify.setblocking(False)
    env = {
        **os.environ,
        "REPO": str(REPO),
        "PREFIX": sys.prefix,
        "PYTHON": sys.executable,
        "STATE": str(state),
        "RUNTIME": str(runtime),
        "CONF": str(conf),
        "NOTIFYDIR": str(unit_dirs["notify"]),
        "HOSTONLY": str(tmp_path / "host-only"),
    }
    (tmp_path / "host-only").touch()  # must not be seen: the daemon's /tmp is its own
    log = tmp_path / "daemon.log"
    sock = runtime / "rtctl.sock"
    with open(log, "wb") as out:
        proc = subprocess.Popen([*argv, "sh", "-c", SETUP], stdout=out, stderr=subprocess.STDOUT, env=env)
    try:
        notes: list[str] = []

        def ready() -> bool:
            try:
                notes.append(notify.recv(4096).decode())
            except BlockingIOError:
                pass
            return any("READY=1" in n for n in notes)

        wait_for("READY=1", ready, proc, log, 30)
        assert sock.is_socket()  # $RUNTIME_DIRECTORY/rtctl.sock, as the operator's clients look
        paths = state / "paths"
        assert stat.S_IMODE(paths.stat().st_mode) == 0o2770  # operators (group rtctl) write here

        # ProtectHome/PrivateTmp hide the operator's files: a path elsewhere is refused by name ...
        refused = api(sock, "load", path=str(EXAMPLE))
        assert not refused["ok"] and os.path.realpath(paths) in refused["error"], refused
        # ... and one put in the state directory's paths folder is taken.
        shutil.copy(EXAMPLE, paths / "cut.path")
        loaded = api(sock, "load", path=str(paths / "cut.path"))
        assert loaded["ok"], loaded
        wait_for("robot connection", lambda: api(sock, "status").get("robot_connected"), proc, log, 30)
        assert api(sock, "arm")["ok"]
        wait_for("start", lambda: api(sock, "start")["ok"], proc, log, 30)
        wait_for("cut", lambda: api(sock, "status").get("phase") == "cut", proc, log, 120)
        robot = cell.request("stats")
        proc.terminate()  # systemctl stop: SIGTERM, hold, flush, exit 0
        assert proc.wait(timeout=15) == 0, log.read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        notify.close()

    assert robot["replies"] > 100 and robot["rsi_timeouts"] == 0, robot
    recordings = sorted((state / "recordings").glob("*.csv"))
    assert len(recordings) == 1, recordings
    rec = load_recording(recordings[0])
    assert len(rec["ipoc"]) >= robot["replies"]  # every reply the robot had is in it
    # Nothing else was written anywhere it could be: the state directory holds only these two.
    assert sorted(p.name for p in state.iterdir()) == ["paths", "recordings"]
