"""The control API socket: born 0660, owned by the daemon's user, refused to everyone else.

The daemon runs as its own user (``rtctl`` under systemd); operators are in its group.  Here the
API server runs as ``nobody:nogroup`` and clients as other users.  They are forked children that
drop privileges with ``os.setgroups/setgid/setuid`` and never exec: the interpreter of this venv
lives under /root, which other users may not execute, and a fork needs no exec.  The tests run
as root (file modes do not bind root); a user outside the group must get EACCES from
``connect()``, a member of the group an answer.
"""

from __future__ import annotations

import asyncio
import grp
import json
import os
import pwd
import re
import signal
import socket
import stat
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from rtctl.api import ApiServer, call
from rtctl.errors import ConfigError
from rtctl.runtime.config import ApiConfig, Config, load_config

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run clients as other users")

NOBODY = pwd.getpwnam("nobody").pw_uid
NOGROUP = grp.getgrnam("nogroup").gr_gid
DAEMON_UID, DAEMON_GID = pwd.getpwnam("daemon").pw_uid, grp.getgrnam("daemon").gr_gid


def drop_to(uid: int, gid: int, groups: list[int]) -> None:
    os.setgroups(groups)
    os.setgid(gid)
    os.setuid(uid)


def client_as(sock: Path, uid: int, gid: int, groups: list[int]) -> str:
    """Connect as another user in a forked child; "EACCES", or the reply's ``ok``."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: never returns into pytest
        code = 0
        try:
            os.close(r)
            drop_to(uid, gid, groups)
            try:
                with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                    s.settimeout(5.0)
                    s.connect(str(sock))
                    s.sendall(b'{"cmd": "status"}\n')
                    out = str(json.loads(s.makefile().readline())["ok"])
            except PermissionError:
                out = "EACCES"
            os.write(w, out.encode())
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    os.close(w)
    with os.fdopen(r) as f:
        out = f.read()
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, "client child failed"
    return out


@pytest.fixture
def nobody_server() -> Iterator[Path]:
    """An ApiServer run by ``nobody:nogroup`` in a forked child, in a directory all may enter."""
    with tempfile.TemporaryDirectory(prefix="rtctl-sec-") as d:
        os.chmod(d, 0o777)  # nobody creates the socket here; others may traverse it
        sock = Path(d) / "rtctl.sock"
        pid = os.fork()
        if pid == 0:
            code = 0
            try:
                drop_to(NOBODY, NOGROUP, [])
                os.umask(0o022)  # as a login shell would leave it: the server must not rely on it

                async def handle(req: dict[str, Any]) -> dict[str, Any]:
                    return {"ok": True}

                async def serve() -> None:
                    async with ApiServer(sock, handle):
                        await asyncio.sleep(60)

                asyncio.run(serve())
            except BaseException:
                code = 1
            finally:
                os._exit(code)
        try:
            deadline = time.monotonic() + 20
            while not sock.exists():
                assert os.waitpid(pid, os.WNOHANG) == (0, 0), "API server child exited"
                assert time.monotonic() < deadline, "API server did not come up"
                time.sleep(0.05)
            yield sock
        finally:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)


def test_socket_is_0660_and_owned_by_the_daemons_user(nobody_server: Path) -> None:
    st = os.stat(nobody_server)
    assert stat.S_ISSOCK(st.st_mode)
    assert stat.S_IMODE(st.st_mode) == 0o660
    assert st.st_uid == pwd.getpwnam("nobody").pw_uid
    assert st.st_gid == 65534  # nogroup: the server's primary group


def test_a_user_outside_the_group_is_refused(nobody_server: Path) -> None:
    assert client_as(nobody_server, DAEMON_UID, DAEMON_GID, [DAEMON_GID]) == "EACCES"


def test_a_member_of_the_daemons_group_is_served(nobody_server: Path) -> None:
    # An operator: their own user, with the daemon's group as a supplementary group.
    assert client_as(nobody_server, DAEMON_UID, DAEMON_GID, [DAEMON_GID, NOGROUP]) == "True"


def test_the_owner_is_served(nobody_server: Path) -> None:
    assert client_as(nobody_server, NOBODY, NOGROUP, []) == "True"


async def test_socket_is_never_world_accessible_even_for_a_moment(tmp_path: Path) -> None:
    """The umask, not the chmod after bind, gives the mode: there is no 0777 window."""
    sock = tmp_path / "api.sock"

    async def handle(req: dict[str, object]) -> dict[str, object]:
        return {"ok": True}

    old = os.umask(0)  # the worst case a parent process could hand the daemon
    try:
        async with ApiServer(sock, handle, 0o660):
            assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
            assert (await call(sock, "status"))["ok"]
        assert not sock.exists()  # removed on exit: no stale socket for the next start
    finally:
        os.umask(old)


@pytest.mark.parametrize("mode", [0o666, 0o777, 0o662, 0o604, 0o661])
def test_a_world_accessible_api_mode_is_refused(mode: int) -> None:
    with pytest.raises(ConfigError, match=f"api.mode: must grant nothing to other users.*{oct(mode)}"):
        Config(api=ApiConfig(mode=mode)).checked()


@pytest.mark.parametrize("mode", [-1, 0o1660, 0o4660, 660])  # 660: decimal, i.e. 0o1224
def test_an_api_mode_that_is_not_a_permission_value_is_refused(mode: int) -> None:
    with pytest.raises(ConfigError, match=f"api.mode: not a permission value.*got {mode}"):
        Config(api=ApiConfig(mode=mode)).checked()


@pytest.mark.parametrize("mode", [0o660, 0o640, 0o600, 0o770])
def test_owner_and_group_modes_are_accepted(mode: int) -> None:
    assert Config(api=ApiConfig(mode=mode)).checked().api.mode == mode


def test_the_config_file_names_the_file_and_the_key(tmp_path: Path) -> None:
    f = tmp_path / "rtctl.toml"
    f.write_text("[api]\nmode = 0o666\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(f))}: api\.mode: .*0o666"):
        load_config(f)
