"""Telemetry against a real Mosquitto on loopback: rates, retained state, last will, outage, commands."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Any

import aiomqtt
import pytest

from rtctl.errors import ConfigError
from rtctl.runtime.mqtt_auth import sign_command
from rtctl.runtime.telemetry import MqttConfig, Telemetry
from rtctl.testing.mosquitto import Mosquitto

SECRET = b"0123456789abcdef-shared-secret"


@pytest.fixture
def broker() -> Iterator[Mosquitto]:
    with Mosquitto() as b:
        yield b


def cfg(port: int, **kw: Any) -> MqttConfig:
    return MqttConfig(enabled=True, port=port, reconnect_min_s=0.1, reconnect_max_s=0.3, keepalive_s=2, **kw)


async def wait_for(pred: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.01)


class Sub:
    """A subscriber that records (t_mono_s, topic, payload, retain) and reconnects by itself."""

    def __init__(self, port: int, topic: str = "rtctl/#", **kw: Any) -> None:
        self.port, self.topic, self.kw = port, topic, kw
        self.got: list[tuple[float, str, bytes, bool]] = []
        self.subscribed = asyncio.Event()

    async def run(self) -> None:
        while True:
            try:
                async with aiomqtt.Client("127.0.0.1", self.port, **self.kw) as c:
                    await c.subscribe(self.topic, qos=1)
                    self.subscribed.set()
                    async for m in c.messages:
                        assert isinstance(m.payload, bytes)
                        self.got.append((time.monotonic(), str(m.topic), m.payload, bool(m.retain)))
            except aiomqtt.MqttError:
                self.subscribed.clear()
                await asyncio.sleep(0.05)

    def on(self, topic: str) -> list[tuple[float, str, bytes, bool]]:
        return [g for g in self.got if g[1] == topic]


@contextlib.asynccontextmanager
async def subscriber(port: int, topic: str = "rtctl/#", **kw: Any) -> AsyncIterator[Sub]:
    sub = Sub(port, topic, **kw)
    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(sub.run(), name="test-subscriber")
        await asyncio.wait_for(sub.subscribed.wait(), 5.0)
        try:
            yield sub
        finally:
            task.cancel()


async def retained(port: int, topic: str) -> bytes:
    """What a newcomer sees on ``topic`` (the retained message)."""
    async with aiomqtt.Client("127.0.0.1", port) as c:
        await c.subscribe(topic)
        async with asyncio.timeout(3.0):
            async for m in c.messages:
                assert m.retain and isinstance(m.payload, bytes)
                return m.payload
    raise AssertionError("unreachable")


async def test_status_and_metrics_are_decimated_latest_wins(broker: Mosquitto) -> None:
    """Counted in events, not seconds: offers made between two chances of the publisher to run
    (no await in between) are at most one publication, and it is the newest of them.  The
    publication rate itself (``mqtt.rate_hz``) is the benchmark's (``rtctl bench telemetry``)."""
    async with subscriber(broker.port) as sub, Telemetry(cfg(broker.port, rate_hz=50.0)) as tm:
        await wait_for(lambda: tm.connected)
        seq = 0
        for burst in range(1, 6):
            for _ in range(100):  # one burst, synchronously: the publisher cannot run meanwhile
                seq += 1
                tm.offer_status({"seq": seq})
                tm.offer_metrics({"seq": seq, "lat_us": 12.5})
            await wait_for(lambda b=burst: len(sub.on("rtctl/cell1/status")) >= b)  # type: ignore[misc]
            await wait_for(lambda b=burst: len(sub.on("rtctl/cell1/metrics")) >= b)  # type: ignore[misc]
            assert len(sub.on("rtctl/cell1/status")) == burst  # one publication per burst, not 100
        await asyncio.sleep(0.1)  # nothing new offered: nothing more is sent
    status = sub.on("rtctl/cell1/status")
    metrics = sub.on("rtctl/cell1/metrics")
    assert len(status) == 5 and len(metrics) == 5
    seqs = [json.loads(p)["seq"] for _, _, p, _ in status]
    assert seqs == [100, 200, 300, 400, 500]  # each the last offer of its burst
    m = json.loads(metrics[-1][2])
    assert m["lat_us"] == 12.5 and m["telemetry"]["superseded"] >= 2 * (500 - 5) - 2


async def test_state_online_retained_and_offline_on_clean_exit(broker: Mosquitto) -> None:
    async with Telemetry(cfg(broker.port, cell="c7")) as tm:
        await wait_for(lambda: tm.connected)
        assert await retained(broker.port, "rtctl/c7/state") == b"online"
    assert await retained(broker.port, "rtctl/c7/state") == b"offline"


async def test_last_will_offline_when_the_client_process_dies(broker: Mosquitto) -> None:
    script = textwrap.dedent(f"""
        import asyncio
        from rtctl.runtime.telemetry import MqttConfig, Telemetry
        async def main():
            async with Telemetry(MqttConfig(enabled=True, port={broker.port}, cell="w1")) as tm:
                while not tm.connected:
                    await asyncio.sleep(0.01)
                print("up", flush=True)
                await asyncio.sleep(30)
        asyncio.run(main())
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline() == b"up\n"
        assert await retained(broker.port, "rtctl/w1/state") == b"online"
        proc.send_signal(signal.SIGKILL)  # no goodbye: only the broker's last will can say offline
        proc.wait(timeout=5.0)
        deadline = time.monotonic() + 5.0
        while (state := await retained(broker.port, "rtctl/w1/state")) != b"offline":
            assert time.monotonic() < deadline, state
            await asyncio.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)
        if proc.stdout is not None:
            proc.stdout.close()


async def test_broker_killed_offers_stay_fast_drops_counted_and_telemetry_resumes(broker: Mosquitto) -> None:
    async with subscriber(broker.port) as sub, Telemetry(cfg(broker.port, alarm_queue=50)) as tm:
        await wait_for(lambda: tm.connected)
        tm.offer_status({"phase": "up"})
        await wait_for(lambda: bool(sub.on("rtctl/cell1/status")))
        broker.kill()
        await wait_for(lambda: not tm.connected)
        # The loop keeps offering while the broker is gone (what an offer costs it, up and down,
        # is `rtctl bench telemetry`'s figure, BENCHMARKS.md).
        for i in range(200):
            tm.offer_status({"phase": "down", "i": i})
            tm.offer_metrics({"i": i})
            tm.alarm({"code": "TEST", "i": i})
            if i % 10 == 0:
                await asyncio.sleep(0.005)  # let the reconnect attempts run in between
        assert tm.counters.dropped == 150  # queue of 50, oldest dropped
        sub.got.clear()
        broker.start()
        await wait_for(lambda: tm.connected and len(sub.on("rtctl/cell1/alarm")) == 50, timeout_s=8.0)
        alarms = [json.loads(p)["i"] for _, _, p, _ in sub.on("rtctl/cell1/alarm")]
        assert alarms == list(range(150, 200))  # the newest 50, in order
        tm.offer_status({"phase": "back"})
        await wait_for(lambda: any(b"back" in p for _, _, p, _ in sub.on("rtctl/cell1/status")))
        assert tm.link.reconnects == 1 and tm.link.outages == 1


async def test_offers_never_block_or_raise_when_there_is_no_broker() -> None:
    from rtctl.testing.mosquitto import free_port

    async with Telemetry(cfg(free_port())) as tm:
        for i in range(1000):  # synchronous calls: they cannot wait for a broker
            tm.offer_status({"i": i})
            tm.alarm({"i": i})
        await asyncio.sleep(0.3)  # several refused connects with backoff
        assert not tm.connected and tm.counters.dropped == 1000 - 256


def password_broker_conf(tmp: str) -> str:
    path = os.path.join(tmp, "passwd")
    subprocess.run(["mosquitto_passwd", "-b", "-c", path, "rtctl", "pw-123"], check=True, capture_output=True)
    return f"password_file {path}\n"


@contextlib.contextmanager
def auth_broker(tmp_path: Any) -> Iterator[tuple[Mosquitto, str, str]]:
    conf = password_broker_conf(str(tmp_path))
    pw = tmp_path / "mqtt.pw"
    pw.write_text("pw-123\n")
    secret = tmp_path / "cmd.secret"
    secret.write_bytes(SECRET + b"\n")
    with Mosquitto(extra_conf=conf, allow_anonymous=False) as b:
        yield b, str(pw), str(secret)


async def test_command_topic_is_off_by_default(tmp_path: Any) -> None:
    assert MqttConfig().commands is False and MqttConfig().enabled is False
    calls: list[tuple[str, dict[str, Any]]] = []
    with auth_broker(tmp_path) as (b, pw, _):
        login = dict(username="rtctl", password_file=pw)
        async with (
            subscriber(b.port, username="rtctl", password="pw-123") as sub,
            Telemetry(cfg(b.port, **login), on_command=lambda n, a: calls.append((n, a))) as tm,
        ):
            await wait_for(lambda: tm.connected)  # username/password from the file work
            async with aiomqtt.Client("127.0.0.1", b.port, username="rtctl", password="pw-123") as c:
                await c.publish("rtctl/cell1/command", sign_command(SECRET, "cell1", "hold"), qos=1)
            await asyncio.sleep(0.3)
        assert calls == [] and tm.counters.commands_accepted == tm.counters.commands_rejected == 0
        assert not sub.on("rtctl/cell1/command/result")


def test_commands_need_credentials_secret_and_handler(tmp_path: Any) -> None:
    with pytest.raises(ConfigError, match=r"requires mqtt\.username"):
        Telemetry(MqttConfig(commands=True, command_secret_file="x"), on_command=print)
    secret = tmp_path / "s"
    secret.write_bytes(SECRET)
    ok = MqttConfig(commands=True, username="u", password="p", command_secret_file=str(secret))
    with pytest.raises(ConfigError, match="no command handler"):
        Telemetry(ok)
    with pytest.raises(ConfigError, match="not allowed over MQTT"):
        MqttConfig(
            commands=True,
            username="u",
            password="p",
            command_secret_file="s",
            command_names=("hold", "resume"),
        ).validate()
    with pytest.raises(ConfigError, match="secret file"):
        Telemetry(
            MqttConfig(commands=True, username="u", password="p", command_secret_file=str(tmp_path / "no")),
            on_command=print,
        )


async def test_signed_command_accepted_bad_hmac_replay_and_motion_rejected(tmp_path: Any) -> None:
    calls: list[tuple[str, dict[str, Any]]] = []
    with auth_broker(tmp_path) as (b, pw, secret):
        c_cfg = cfg(b.port, username="rtctl", password_file=pw, commands=True, command_secret_file=secret)
        async with (
            subscriber(b.port, "rtctl/cell1/command/result", username="rtctl", password="pw-123") as sub,
            Telemetry(c_cfg, on_command=lambda n, a: calls.append((n, a))) as tm,
        ):
            await wait_for(lambda: tm.connected)
            await asyncio.sleep(0.1)  # the command subscription is made right after connecting
            good = sign_command(SECRET, "cell1", "hold", {"reason": "operator"})
            forged = sign_command(b"not-the-secret-at-all!!", "cell1", "stop")
            tampered = json.loads(good)
            tampered["body"] = tampered["body"].replace("hold", "stop")
            msgs = [
                good,
                good,  # replay
                forged,
                json.dumps(tampered).encode(),
                sign_command(SECRET, "cell1", "resume"),  # would start motion: never over MQTT
                sign_command(SECRET, "cell1", "stop", ts=time.time() - 120),  # outside the window
                sign_command(SECRET, "other-cell", "stop"),
                b"__import__('os').system('touch /tmp/pwned')",
            ]
            async with aiomqtt.Client("127.0.0.1", b.port, username="rtctl", password="pw-123") as c:
                for m in msgs:
                    await c.publish("rtctl/cell1/command", m, qos=1)
            await wait_for(lambda: len(sub.got) == len(msgs))
        assert calls == [("hold", {"reason": "operator"})]
        assert tm.counters.commands_accepted == 1 and tm.counters.commands_rejected == 7
        reasons = [json.loads(p).get("reason", "ok") for _, _, p, _ in sub.got]
        assert reasons == [
            "ok",
            "replayed nonce",
            "bad signature",
            "bad signature",
            "command 'resume' not allowed",
            "timestamp outside ±30 s window",
            "command for another cell",
            "not a command envelope",
        ]


async def test_a_command_is_bounded_in_size_and_time(tmp_path: Any) -> None:
    """A 5 MB message is refused unparsed; a handler that hangs is given up on, and the next obeyed."""
    calls: list[str] = []

    async def on_command(name: str, args: dict[str, Any]) -> None:
        calls.append(name)
        if name == "hold":
            await asyncio.sleep(60)  # a handler that never returns

    with auth_broker(tmp_path) as (b, pw, secret):
        c_cfg = cfg(
            b.port,
            username="rtctl",
            password_file=pw,
            commands=True,
            command_secret_file=secret,
            command_timeout_s=0.2,
        )
        async with (
            subscriber(b.port, "rtctl/cell1/command/result", username="rtctl", password="pw-123") as sub,
            Telemetry(c_cfg, on_command=on_command) as tm,
        ):
            await wait_for(lambda: tm.connected)
            await asyncio.sleep(0.1)  # the command subscription is made right after connecting
            async with aiomqtt.Client("127.0.0.1", b.port, username="rtctl", password="pw-123") as c:
                await c.publish("rtctl/cell1/command", sign_command(SECRET, "cell1", "hold"), qos=1)
                await c.publish("rtctl/cell1/command", b"{" + b" " * (5 * 1024 * 1024), qos=1)
                await c.publish("rtctl/cell1/command", sign_command(SECRET, "cell1", "stop"), qos=1)
            await wait_for(lambda: len(sub.got) == 2)
        assert calls == ["hold", "stop"]
        assert tm.counters.commands_timed_out == 1 and tm.counters.commands_rejected == 1
        reasons = [json.loads(p).get("reason", "ok") for _, _, p, _ in sub.got]
        assert reasons == ["message longer than 4096 bytes", "ok"]
