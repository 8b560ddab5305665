"""MQTT telemetry (aiomqtt): decimated status/metrics, alarms, retained online/offline state.

The control loop calls :meth:`Telemetry.offer_status`, :meth:`offer_metrics` and :meth:`alarm`;
they only store into memory and return in about a microsecond (``rtctl bench telemetry``), never
block and never raise because of the broker.  One named publisher task per connection does the
network:

- status and metrics are *latest wins* slots published at ``rate_hz`` (decimation: however often
  the loop offers, at most ``rate_hz`` messages per topic; a superseded offer is counted, not sent);
- alarms go into a bounded queue of ``alarm_queue`` entries; when it is full the **oldest** alarm
  is dropped and counted in ``counters.dropped`` (the newest alarms describe the cell now; every
  alarm is in the daemon's log and recording anyway, MQTT is a view);
- ``<prefix>/<cell>/state`` is retained "online" after connecting, "offline" on a clean exit, and
  the broker publishes the last will "offline" (retained) when the link dies.

The broker being down only means the link (drivers/link.py) waits with backoff and retries; offers
keep landing in the slots and the queue.  The optional command topic is in
:mod:`rtctl.runtime.mqtt_auth` and docs/mqtt.md.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import inspect
import json
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import asdict, dataclass
from typing import Any

import aiomqtt

from rtctl.configcheck import InRange, Require, Rule, backoff, port, positive, validated
from rtctl.drivers.link import Backoff, SupervisedLink
from rtctl.errors import ConfigError
from rtctl.runtime.mqtt_auth import (
    ALLOWED_COMMANDS,
    MAX_BODY_BYTES,
    CommandRejected,
    CommandVerifier,
    read_secret,
)

log = logging.getLogger(__name__)

OnCommand = Callable[[str, dict[str, Any]], Awaitable[None] | None]


@dataclass(frozen=True, slots=True)
class MqttConfig:
    """``[mqtt]``: broker, topics, rates, credentials, TLS and the (off by default) command topic."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 1883
    topic_prefix: str = "rtctl"
    cell: str = "cell1"
    client_id: str = ""  # "" → "rtctl-<cell>"
    rate_hz: float = 10.0  # status and metrics, each
    alarm_queue: int = 256
    keepalive_s: int = 10  # the broker sends the last will after ~1.5 × this without traffic
    timeout_s: float = 3.0
    reconnect_min_s: float = 0.5
    reconnect_max_s: float = 30.0
    username: str | None = None
    password: str | None = None
    password_file: str | None = None  # preferred over an inline password
    tls: bool = False
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    commands: bool = False
    command_secret_file: str | None = None
    command_window_s: float = 30.0
    command_names: tuple[str, ...] = ("status", "hold", "stop")
    # A command message longer than this is refused before it is parsed (bytes).  The MQTT client
    # holds a message whole before it is seen: bound what reaches the daemon at the broker too
    # (mosquitto: ``message_size_limit``, docs/mqtt.md).
    command_max_bytes: int = MAX_BODY_BYTES
    # Verifying, obeying and answering one command must be done within this long (seconds); the
    # broker's messages wait in a queue of ``command_queue``, and those past it are dropped.
    command_timeout_s: float = 2.0
    command_queue: int = 32

    def check(self) -> list[Rule]:
        """The section's rules (rtctl/configcheck.py); the daemon checks them at start."""

        def topic_part(v: str) -> bool:
            return bool(v) and not any(c in v for c in "+#\0") and "//" not in v and v.strip("/") == v

        has_password = self.password is not None or self.password_file is not None
        return [
            port("port"),
            *positive("rate_hz", "timeout_s", "command_window_s", "command_timeout_s"),
            *backoff(self.reconnect_min_s),
            *(InRange(k, 1) for k in ("alarm_queue", "keepalive_s", "command_max_bytes", "command_queue")),
            *(
                Require(k, topic_part(getattr(self, k)), "is not a valid topic part", getattr(self, k))
                for k in ("topic_prefix", "cell")
            ),
            # Neither value is shown: one is a password.
            Require(
                "password_file",
                self.password is None or self.password_file is None,
                "give {sec}password or {sec}password_file, not both",
            ),
            Require(
                "key_file",
                (self.cert_file is None) == (self.key_file is None),
                "goes with {sec}cert_file, and {sec}cert_file with it",
                self.key_file,
            ),
            Require(
                "commands",
                not self.commands or (bool(self.username) and has_password),
                "true requires {sec}username and a password",
                True,
            ),
            Require(
                "commands",
                not self.commands or bool(self.command_secret_file),
                "true requires {sec}command_secret_file",
                True,
            ),
            Require(
                "command_names",
                not self.commands or set(self.command_names) <= ALLOWED_COMMANDS,
                f"not allowed over MQTT: {sorted(set(self.command_names) - ALLOWED_COMMANDS)}",
                self.command_names,
            ),
        ]

    def validate(self) -> None:
        """ConfigError naming the key unless every rule holds (a Telemetry built on its own)."""
        validated(self, prefix="mqtt")

    def topic(self, leaf: str) -> str:
        return f"{self.topic_prefix}/{self.cell}/{leaf}"


@dataclass(slots=True)
class TelemetryCounters:
    offered: int = 0
    superseded: int = 0  # status/metrics replaced before they were sent (decimation; normal)
    dropped: int = 0  # alarms lost because the queue was full (oldest first)
    published: int = 0
    publish_errors: int = 0
    commands_accepted: int = 0
    commands_rejected: int = 0
    commands_timed_out: int = 0  # not verified, obeyed and answered within mqtt.command_timeout_s


class Telemetry(SupervisedLink):
    """``async with Telemetry(cfg, on_command=...) as tm:``; the offer_* calls are loop-safe and O(1)."""

    link_errors = (aiomqtt.MqttError, OSError, TimeoutError)

    def __init__(self, config: MqttConfig, *, on_command: OnCommand | None = None) -> None:
        config.validate()
        self.config = config
        super().__init__(
            f"mqtt broker {config.host}:{config.port}",
            Backoff(config.reconnect_min_s, config.reconnect_max_s),
        )
        self.counters = TelemetryCounters()
        self._status: dict[str, Any] | None = None
        self._metrics: dict[str, Any] | None = None
        self._alarms: collections.deque[dict[str, Any]] = collections.deque()
        self._on_command = on_command
        self._password = config.password
        self._verifier: CommandVerifier | None = None
        try:
            if config.password_file is not None:
                self._password = read_secret_text(config.password_file)
            if config.commands:
                if on_command is None:
                    raise ConfigError("mqtt.commands = true but the daemon gave no command handler")
                assert config.command_secret_file is not None
                secret = read_secret(config.command_secret_file)
                names = frozenset(config.command_names)
                self._verifier = CommandVerifier(
                    secret, config.cell, names, config.command_window_s, config.command_max_bytes
                )
        except (OSError, ValueError) as exc:
            raise ConfigError(f"mqtt: cannot read a secret file: {exc}") from exc

    # -- called from the control loop: memory only ------------------------------------------------
    def offer_status(self, status: dict[str, Any]) -> None:
        self.counters.offered += 1
        if self._status is not None:
            self.counters.superseded += 1
        self._status = dict(status)  # a shallow copy: the loop may reuse its dict

    def offer_metrics(self, metrics: dict[str, Any]) -> None:
        self.counters.offered += 1
        if self._metrics is not None:
            self.counters.superseded += 1
        self._metrics = dict(metrics)

    def alarm(self, alarm: dict[str, Any]) -> None:
        self.counters.offered += 1
        if len(self._alarms) >= self.config.alarm_queue:
            self._alarms.popleft()
            self.counters.dropped += 1
        self._alarms.append(dict(alarm))

    def _client(self) -> aiomqtt.Client:
        c = self.config
        tls = (
            aiomqtt.TLSParameters(ca_certs=c.ca_file, certfile=c.cert_file, keyfile=c.key_file)
            if c.tls
            else None
        )
        return aiomqtt.Client(
            c.host,
            c.port,
            identifier=c.client_id or f"rtctl-{c.cell}",
            username=c.username,
            password=self._password,
            will=aiomqtt.Will(c.topic("state"), b"offline", qos=1, retain=True),
            keepalive=c.keepalive_s,
            timeout=c.timeout_s,
            tls_params=tls,
            clean_session=True,
            max_queued_incoming_messages=c.command_queue,
        )

    async def _session(self) -> None:
        c = self.config
        async with self._client() as client:
            await client.publish(c.topic("state"), b"online", qos=1, retain=True)
            self._up(f"as {c.topic('state')}")
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._publish_loop(client), name="mqtt-publish")
                    tg.create_task(self._inbox_loop(client), name="mqtt-inbox")
            except asyncio.CancelledError:
                # leaving on purpose: say "offline" ourselves (the will is only for a dead link)
                self.connected = False
                with contextlib.suppress(aiomqtt.MqttError, TimeoutError):
                    await client.publish(c.topic("state"), b"offline", qos=1, retain=True, timeout=1.0)
                raise

    async def _publish_loop(self, client: aiomqtt.Client) -> None:
        c = self.config
        period_s = 1.0 / c.rate_hz
        next_s = time.monotonic()
        while True:
            while self._alarms:
                await self._send(client, c.topic("alarm"), self._alarms[0], qos=1)
                self._alarms.popleft()  # only once it is out: an outage mid-send keeps it queued
            for leaf in ("status", "metrics"):
                snapshot = self._status if leaf == "status" else self._metrics
                if snapshot is not None:
                    if leaf == "status":
                        self._status = None
                    else:
                        self._metrics = None
                    if leaf == "metrics":
                        snapshot = {**snapshot, "telemetry": asdict(self.counters) | asdict(self.link)}
                    await self._send(client, c.topic(leaf), snapshot, qos=0)
            next_s += period_s
            now = time.monotonic()
            next_s = max(next_s, now)  # after a stall, do not burst to catch up
            await asyncio.sleep(next_s - now)

    async def _send(self, client: aiomqtt.Client, topic: str, obj: dict[str, Any], qos: int) -> None:
        payload = json.dumps(obj, default=_jsonable, separators=(",", ":"))
        try:
            await client.publish(topic, payload, qos=qos)
        except aiomqtt.MqttError:
            self.counters.publish_errors += 1
            raise
        self.counters.published += 1

    async def _inbox_loop(self, client: aiomqtt.Client) -> None:
        """Commands, when enabled; always the link watch: the iterator raises as soon as the link drops.

        Without it an outage would only be noticed at the next publish or after the keepalive.
        """
        topic = self.config.topic("command")
        if self._verifier is not None:
            await client.subscribe(topic, qos=1)
        async for message in client.messages:
            if self._verifier is None or str(message.topic) != topic:
                continue  # not subscribed to anything else; ignore whatever the broker sends
            payload = message.payload if isinstance(message.payload, bytes) else str(message.payload).encode()
            try:
                async with asyncio.timeout(self.config.command_timeout_s):
                    await self._handle_command(client, topic, payload)
            except TimeoutError:
                self.counters.commands_timed_out += 1
                log.warning("mqtt command not done within %g s; dropped", self.config.command_timeout_s)

    async def _handle_command(self, client: aiomqtt.Client, topic: str, payload: bytes) -> None:
        assert self._verifier is not None and self._on_command is not None
        try:
            cmd = self._verifier.verify(payload)
        except CommandRejected as exc:
            self.counters.commands_rejected += 1
            log.warning("mqtt command rejected: %s", exc)
            await client.publish(f"{topic}/result", json.dumps({"ok": False, "reason": str(exc)}))
            return
        self.counters.commands_accepted += 1
        log.info("mqtt command accepted: %s %s", cmd.name, cmd.args)
        result = self._on_command(cmd.name, cmd.args)
        if inspect.isawaitable(result):
            await result
        ack = {"ok": True, "name": cmd.name, "nonce": cmd.nonce}
        await client.publish(f"{topic}/result", json.dumps(ack))


def read_secret_text(path: str) -> str:
    with open(path, encoding="utf-8") as f:
        return f.read().strip()


def _jsonable(obj: object) -> object:
    # numpy scalars and arrays, enums, dataclasses: whatever the loop put in, a readable form
    item = getattr(obj, "tolist", None) or getattr(obj, "item", None)
    if callable(item):
        return item()
    return str(obj)
