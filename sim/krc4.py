"""KRC4 emulator: the robot side of RSI, as the real controller behaves.

- The robot is the clock: a ``<Rob>`` datagram every cycle on an *absolute* schedule
  (t0 + k·cycle), whether or not the last one was answered.  A real KRC4 never falls behind it;
  this process can (a stalled VM, a cycle whose own work ran over), and whenever it sends late the
  schedule is moved on (``own_late_sends``; ``own_overruns`` when by more than half a cycle), so
  the sensor always has a whole cycle from the packet and our lateness is never the daemon's miss.
- IPOC is a millisecond stamp: +4 per 4 ms cycle (+12 at ``IPO``).
- A cycle whose reply does not arrive before the next packet is due, or carries the wrong IPOC,
  is a miss: counted in ``<Delay D=…>``; after ``timeout_cycles`` consecutive misses RSI shuts
  down and the robot stops (no more packets).
- ``#RELATIVE``: each correction is added to the accumulated one; ``#ABSOLUTE``: each is the total.
  On a miss, HOLDON=1 repeats the last correction, HOLDON=0 uses zero (absolute + HOLDON=0 snaps
  back to the start pose: that is what the real robot does).
- The robot-side POSCORR limits cap the *total* correction silently, as the real one does.
- A reply whose ``<Stop>`` (a RECEIVE BOOL wired to a STOP object in mode ExitMoveCorr) rises to 1
  ends RSI_MOVECORR(): the program switches RSI off and ends, no more packets are sent, and the
  stats say ``program_state: "done"`` (krl/README.md).
- ``rtctl sim krc4 --rsi-config krl/X_ethernet.xml`` configures all of this from the robot's own
  files (sim/krc4_config.py): address, port, SENTYPE, the SEND and RECEIVE tags, HOLDON, and
  from the KRL program's RSI_ON the mode and the cycle.

Reply latency is measured from just before ``sendto`` to the kernel's receive timestamp of the
reply (SO_TIMESTAMPNS), so this process's own scheduling does not inflate the figures.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rtctl.drivers.rsi_protocol import CART, JOINT
from rtctl.sim.world import World

log = logging.getLogger(__name__)

_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
# Sent later than this after its tick, a packet moves the schedule on (see _session): the sleep's
# own spin tolerance, so an on-time robot keeps its phase.
OWN_LATENESS_S = 0.0002


@dataclass
class Krc4Config:
    daemon_host: str = "127.0.0.1"
    daemon_port: int = 49152
    cycle_ms: int = 4  # 4 = #IPO_FAST, 12 = #IPO
    mode: str = "relative"  # RSI_ON(#RELATIVE) or (#ABSOLUTE)
    holdon: int = 0  # RSI HOLDON: 0 = zero on a miss, 1 = repeat the last correction
    timeout_cycles: int = 100  # consecutive misses before RSI shuts down
    correction: str = "cartesian"  # or "joint" (AK A1..A6; needs a joint model)
    element: str = "RKorr"
    root_type_attr: str = "TYPE"  # public setups spell it TYPE or Type
    # POSCORR total limits (mm / deg). Sensor-guided motion streams the whole path as corrections,
    # so the window must cover the path: ±150 mm, as in krl/README.md. KUKA's examples use ±5 mm.
    limit_mm: float = 150.0
    limit_deg: float = 5.0
    limit_joint_deg: float = 10.0  # AXISCORR total limit per joint (joint corrections)
    max_seconds: float = 3600.0  # every run is bounded
    ipoc_start: int = 1_000_000
    # After RSI shuts down, the emulated robot program calls RSI_ON again after this long (an
    # operator restarting it); < 0: stay stopped and end the emulator.
    rsi_retry_s: float = 1.0
    # The RECEIVE BOOL wired to the STOP object (mode ExitMoveCorr): its rising edge ends
    # RSI_MOVECORR() (krl/*_ethernet.xml); None: the context has no STOP object.
    stop_element: str | None = "Stop"
    # The capture program (krl/rtctl_capture.src): RSI on at each of these poses in turn, the
    # next after each Stop, the program's end after the last; () : the cut program.  ``ptp_s``:
    # how long the PTP from one pose to the next takes (RSI off meanwhile).
    capture_poses: tuple[tuple[float, ...], ...] = ()
    ptp_s: float = 1.5
    sentype: str | None = None  # the <Sen Type="..."> the robot takes (CONFIG/SENTYPE); None: any
    # The SEND list as (wire element, keys): keys None for the robot's own values (RIst, RSol,
    # AIPos, ASPos, Delay), attribute names for a grouped input (<DiL A="0"/>), () for a plain one
    # (<DiL>0</DiL>; inputs read 0: no RSI object feeds them here).  None: the five of krl/.
    send: tuple[tuple[str, tuple[str, ...] | None], ...] | None = None


@dataclass
class Krc4Stats:
    cycles: int = 0  # packets sent
    replies: int = 0  # on-time replies with the right IPOC
    misses: int = 0  # no reply in the cycle (what Delay counts)
    wrong_ipoc: int = 0
    unparsable: int = 0
    max_consecutive_misses: int = 0
    rsi_stopped: bool = False  # RSI shut down by timeout after the sensor had answered
    rsi_timeouts: int = 0  # such shutdowns
    rsi_on_failures: int = 0  # RSI_ON with nobody answering at all (daemon not up yet)
    sessions: int = 0
    rsi_off: bool = False  # the robot program switched RSI off and ended
    unanswered_before_connect: int = 0
    # ... of which the sensor did answer, too late (a daemon still starting): they reached it.
    replied_late_before_connect: int = 0
    late_arrivals: int = 0  # replies read after their cycle had closed
    wrong_sentype: int = 0  # replies whose <Sen Type> is not CONFIG/SENTYPE: not taken
    movecorr_stops: int = 0  # RSI_MOVECORR() ended by the sensor's Stop
    # "running"; "done" once the program ended (RSI_MOVECORR returned on Stop, or RSI_OFF was asked
    # for); "stopped" when RSI shut down and the program was not restarted, or the emulator stopped.
    program_state: str = "running"
    capped_cycles: int = 0  # cycles where POSCORR capped the correction
    late_sent: int = 0  # packets sent late on purpose (fault injection "late")
    late_sent_missed: int = 0  # ... whose reply still missed the (shortened) cycle
    # Packets this emulator itself sent late (its process was stalled, or its own work ran over):
    # the schedule is moved on instead, so the daemon always gets a whole cycle to answer.
    own_late_sends: int = 0
    own_overruns: int = 0  # ... of them more than half a cycle late
    max_own_lateness_ms: float = 0.0
    latencies_us: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, object]:
        lat = np.array(self.latencies_us) if self.latencies_us else np.array([np.nan])
        pct = {f"p{p}": float(np.percentile(lat, p)) for p in (50, 99, 99.9)}
        return {
            "cycles": self.cycles,
            "replies": self.replies,
            "late_replies": self.misses,
            "wrong_ipoc": self.wrong_ipoc,
            "unparsable": self.unparsable,
            "max_consecutive_misses": self.max_consecutive_misses,
            "rsi_stopped": self.rsi_stopped,
            "rsi_timeouts": self.rsi_timeouts,
            "rsi_on_failures": self.rsi_on_failures,
            "sessions": self.sessions,
            "rsi_off": self.rsi_off,
            "unanswered_before_connect": self.unanswered_before_connect,
            "replied_late_before_connect": self.replied_late_before_connect,
            "late_arrivals": self.late_arrivals,
            "wrong_sentype": self.wrong_sentype,
            "movecorr_stops": self.movecorr_stops,
            "program_state": self.program_state,
            "capped_cycles": self.capped_cycles,
            "late_sent": self.late_sent,
            "late_sent_missed": self.late_sent_missed,
            "own_late_sends": self.own_late_sends,
            "own_overruns": self.own_overruns,
            "max_own_lateness_ms": round(self.max_own_lateness_ms, 1),
            "latency_us": {**pct, "max": float(np.max(lat)), "n": len(self.latencies_us)},
        }


def _parse_reply(data: bytes, element: str, keys: tuple[str, ...]) -> tuple[int, list[float]] | None:
    """Pull IPOC and the correction out of a ``<Sen>`` reply (tolerant, like the robot)."""
    try:
        text = data.decode("ascii")
        i = text.index("<IPOC>") + 6
        ipoc = int(text[i : text.index("</IPOC>", i)])
        j = text.index(f"<{element} ")
        body = text[j : text.index(">", j)]
        vals = []
        for k in keys:
            a = body.index(f' {k}="') + len(k) + 3
            vals.append(float(body[a : body.index('"', a)]))
    except (ValueError, UnicodeDecodeError):
        return None
    if not all(np.isfinite(vals)):
        return None
    return ipoc, vals


def _reply_stop(data: bytes, element: str) -> bool:
    """Whether a reply's ``<element>`` (the Stop BOOL) reads 1; absent or 0 is False."""
    i = data.find(b"<" + element.encode("ascii") + b">")
    if i < 0:
        return False
    j = i + len(element) + 2
    return data[j : data.find(b"<", j)].strip() in (b"1", b"TRUE", b"true")


_SEN_TYPE = re.compile(rb'\s*<Sen\s+(?:Type|TYPE)="([^"]*)"')


def _sentype_of(data: bytes) -> str | None:
    m = _SEN_TYPE.match(data)
    return None if m is None else m.group(1).decode("ascii", "replace")


class Krc4Emulator:
    """Runs the RSI cycle in its own thread: ``start()``, ``stop()``, ``stats``."""

    def __init__(self, config: Krc4Config, world: World) -> None:
        self.cfg = config
        self.world = world
        self.stats = Krc4Stats()
        self.total = np.zeros(6)  # accumulated correction as the robot applies it
        self._last_corr = np.zeros(6)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # Fault injection (tests): datagrams to swallow, cycles to send late, restart request.
        self.drop_next = 0
        self.late_next = 0
        self.late_extra_ms = 0.0
        self.restart_requested = False
        self.rsi_off_requested = False  # the robot program calls RSI_OFF and ends
        self.q_deg = np.zeros(6)
        self.on_cycle: Callable[[float], None] | None = None  # world physics hook per cycle
        # Ground truth for tests: (true tool pose, commanded pose) per cycle, last 10 minutes.
        self.truth: deque[tuple[tuple[float, ...], tuple[float, ...]]] = deque(maxlen=150_000)
        self.stopped_event = threading.Event()
        self._stop_level = False  # the Stop input as the STOP object last saw it (it fires on a rise)
        self._reply_stop = False  # ... in the reply taken this cycle

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="krc4-ipo", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    # ------------------------------------------------------------------ the cycle
    def _packet(self, ipoc: int) -> bytes:
        a, c = self.world.actual, self.world.commanded
        q = getattr(self.world, "q_act", self.q_deg)
        qs = getattr(self.world, "q_cmd", self.q_deg)
        if self.cfg.send is not None:
            return self._packet_of_send_list(ipoc, a, c, q, qs)

        def cart(name: str, p: np.ndarray) -> str:
            return f"<{name} " + " ".join(f'{k}="{v:.4f}"' for k, v in zip(CART, p, strict=True)) + " />"

        def joint(name: str, p: np.ndarray) -> str:
            return f"<{name} " + " ".join(f'{k}="{v:.4f}"' for k, v in zip(JOINT, p, strict=True)) + " />"

        return (
            f'<Rob {self.cfg.root_type_attr}="KUKA">'
            + cart("RIst", a)
            + cart("RSol", c)
            + joint("AIPos", q)
            + joint("ASPos", qs)
            + f'<Delay D="{self.stats.misses}" />'
            + f"<IPOC>{ipoc}</IPOC></Rob>"
        ).encode("ascii")

    def _packet_of_send_list(
        self, ipoc: int, a: np.ndarray, c: np.ndarray, q: np.ndarray, qs: np.ndarray
    ) -> bytes:
        """The packet of a configured SEND list, in its order (the shipped configs' is the default's)."""

        def pose(name: str, keys: tuple[str, ...], p: np.ndarray) -> str:
            return f"<{name} " + " ".join(f'{k}="{v:.4f}"' for k, v in zip(keys, p, strict=True)) + " />"

        own = {
            "RIst": lambda: pose("RIst", CART, a),
            "RSol": lambda: pose("RSol", CART, c),
            "AIPos": lambda: pose("AIPos", JOINT, q),
            "ASPos": lambda: pose("ASPos", JOINT, qs),
            "Delay": lambda: f'<Delay D="{self.stats.misses}" />',
        }
        parts = [f'<Rob {self.cfg.root_type_attr}="KUKA">']
        for name, keys in self.cfg.send or ():
            if keys is None:
                parts.append(own[name]())
            elif keys:
                parts.append(f"<{name} " + " ".join(f'{k}="0"' for k in keys) + " />")
            else:
                parts.append(f"<{name}>0</{name}>")
        parts.append(f"<IPOC>{ipoc}</IPOC></Rob>")
        return "".join(parts).encode("ascii")

    def _apply(self, corr: np.ndarray | None) -> None:
        cfg = self.cfg
        if corr is None:  # missed cycle: HOLDON decides what the robot uses
            corr = self._last_corr if cfg.holdon else np.zeros(6)
        else:
            self._last_corr = corr
        new = self.total + corr if cfg.mode == "relative" else corr.copy()
        if cfg.correction == "joint":
            lim = np.full(6, cfg.limit_joint_deg)
        else:
            lim = np.array([cfg.limit_mm] * 3 + [cfg.limit_deg] * 3)
        capped = np.clip(new, -lim, lim)
        if np.any(capped != new):
            self.stats.capped_cycles += 1
        self.total = capped

    def _run(self) -> None:
        """The robot program: RSI_ON, cycle until stopped; optionally again after a pause."""
        _above_the_process()
        cfg = self.cfg
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        sock.bind(("127.0.0.1", 0))
        t_start = time.perf_counter()
        ipoc = cfg.ipoc_start
        poses = list(cfg.capture_poses)
        if poses:
            self.world.ptp(poses.pop(0))
        stops_seen = 0
        try:
            while not self._stop.is_set():
                t_session = time.perf_counter()
                answered = self._session(sock, ipoc, t_start)
                ipoc += round((time.perf_counter() - t_session) * 1000.0)
                if self._stop.is_set() or time.perf_counter() - t_start >= cfg.max_seconds:
                    break
                if poses and self.stats.movecorr_stops > stops_seen and not self.rsi_off_requested:
                    stops_seen = self.stats.movecorr_stops  # RSI_OFF, PTP to the next pose, RSI_ON
                    t_ptp = time.perf_counter()
                    self.world.ptp(poses.pop(0))
                    self.total = np.zeros(6)
                    self._last_corr = np.zeros(6)
                    if self._stop.wait(cfg.ptp_s):
                        break
                    ipoc += round((time.perf_counter() - t_ptp) * 1000.0)
                    continue
                if self.rsi_off_requested or self.stats.movecorr_stops:
                    # RSI_MOVECORR() returned (Stop) or the program was told to end: RSI_OFF, retract.
                    self.stats.rsi_off = True
                    self.stats.program_state = "done"
                    log.info("RSI_OFF: robot program ended")
                    break
                if answered:
                    self.stats.rsi_stopped = True
                    self.stats.rsi_timeouts += 1
                else:
                    self.stats.rsi_on_failures += 1
                if cfg.rsi_retry_s < 0 or self._stop.wait(cfg.rsi_retry_s):
                    break
                ipoc += int(cfg.rsi_retry_s * 1000)
                self.world.reset_robot()
                self.total = np.zeros(6)
                self._last_corr = np.zeros(6)
        finally:
            sock.close()
            if self.stats.program_state == "running":
                self.stats.program_state = "stopped"
            self.stopped_event.set()

    def _session(self, sock: socket.socket, ipoc: int, t_start: float) -> bool:
        """One RSI_ON … shutdown; True if the sensor ever answered."""
        cfg = self.cfg
        dt = cfg.cycle_ms / 1000.0
        keys = JOINT if cfg.correction == "joint" else CART
        dest = (cfg.daemon_host, cfg.daemon_port)
        st = self.stats
        st.sessions += 1
        consecutive = 0
        answered = False
        self._stop_level = False
        t0 = time.perf_counter()
        k = 0
        while not self._stop.is_set() and time.perf_counter() - t_start < cfg.max_seconds:
            if self.rsi_off_requested:
                return answered
            if self.restart_requested:  # RSI_OFF, a pause, RSI_ON: corrections are gone
                self.restart_requested = False
                self.world.reset_robot()
                self.total = np.zeros(6)
                self._last_corr = np.zeros(6)
                ipoc += 2000  # the millisecond stamp moved on meanwhile
            deadline = t0 + k * dt
            sent_late = self.late_next > 0
            if sent_late:
                self.late_next -= 1
                st.late_sent += 1
                deadline += self.late_extra_ms / 1000.0
            # Built before the sleep (the robot last moved at the end of the last cycle), and the
            # lateness judged just before the send: a stall of this process while it formats the
            # packet (another thread holding the GIL, a garbage collection) is then our late send,
            # and the schedule moves on, instead of time taken from the sensor's cycle.
            pkt = self._packet(ipoc)
            _sleep_until(deadline)
            behind_s = time.perf_counter() - deadline
            t_send_ns = time.time_ns()
            if self.drop_next > 0:
                self.drop_next -= 1
            else:
                try:
                    sock.sendto(pkt, dest)
                except OSError:
                    pass  # ICMP "port unreachable" from the last send: nobody listening yet
            t0 = schedule_after_send(t0, behind_s)
            if behind_s > OWN_LATENESS_S:
                st.own_late_sends += 1
                if behind_s > 0.5 * dt:
                    st.own_overruns += 1
                st.max_own_lateness_ms = max(st.max_own_lateness_ms, behind_s * 1000.0)
            st.cycles += 1
            corr = self._await_reply(sock, ipoc, t_send_ns, t0 + (k + 1) * dt, keys)
            if corr is None:
                # Before the sensor has answered once, silence is "RSI_ON found nobody", not a
                # late reply; after that every silent cycle is a miss the robot counts.
                if answered:
                    st.misses += 1
                    st.late_sent_missed += sent_late
                else:
                    st.unanswered_before_connect += 1
                consecutive += 1
                st.max_consecutive_misses = max(st.max_consecutive_misses, consecutive)
                if consecutive >= cfg.timeout_cycles:
                    log.error("RSI timeout: %d consecutive misses; robot stopped", consecutive)
                    return answered
            else:
                consecutive = 0
                if st.replies == 1:
                    # The run's first in-time reply: every late reply so far answered a start-up
                    # packet, so those start-up packets did reach the sensor.
                    st.replied_late_before_connect = st.late_arrivals + st.wrong_ipoc
                answered = True
            self._apply(corr)
            if cfg.correction == "joint":
                self.world.robot_step(dt, self.total, joint=True)
            else:
                self.world.robot_step(dt, self.total)
            self.truth.append((tuple(self.world.true_tool_pose()), tuple(self.world.commanded)))
            if self.on_cycle is not None:
                self.on_cycle(dt)
            if corr is not None and cfg.stop_element is not None:
                rose = self._reply_stop and not self._stop_level
                self._stop_level = self._reply_stop
                if rose:  # the STOP object (ExitMoveCorr) fires: RSI_MOVECORR() returns
                    st.movecorr_stops += 1
                    log.info("Stop from the sensor at IPOC %d: RSI_MOVECORR() returns", ipoc)
                    return answered
            k += 1
            ipoc += cfg.cycle_ms
        return answered

    def _await_reply(
        self, sock: socket.socket, ipoc: int, t_send_ns: int, deadline: float, keys: tuple[str, ...]
    ) -> np.ndarray | None:
        """This cycle's reply if it *arrived* (kernel timestamp) before the next packet is due.

        Judging by the kernel's arrival time rather than by when this thread got to read it keeps
        the emulator honest on a loaded machine: a late wake-up of ours is not the daemon's miss.
        """
        st = self.stats
        deadline_rt_ns = time.time_ns() + int((deadline - time.perf_counter()) * 1e9)  # same instant
        while True:
            remaining = deadline - time.perf_counter()
            sock.settimeout(max(remaining, 0.0))
            try:
                data, anc, _flags, _addr = sock.recvmsg(4096, socket.CMSG_SPACE(16))
            except (TimeoutError, BlockingIOError):
                return None
            except OSError:  # ICMP unreachable surfaces here on Linux; keep waiting for the deadline
                _sleep_until(deadline)
                return None
            t_rx_ns = time.time_ns()
            for level, typ, cdata in anc:
                if level == socket.SOL_SOCKET and typ == _SO_TIMESTAMPNS and len(cdata) >= 16:
                    sec, nsec = struct.unpack("qq", cdata[:16])
                    t_rx_ns = sec * 1_000_000_000 + nsec
            if t_rx_ns > deadline_rt_ns:
                st.late_arrivals += 1
                return None  # arrived after the cycle closed: a miss for this cycle
            if self.cfg.sentype is not None and _sentype_of(data) != self.cfg.sentype:
                st.wrong_sentype += 1  # not the sensor this config names
                continue
            parsed = _parse_reply(data, self.cfg.element, keys)
            if parsed is None:
                st.unparsable += 1
                continue
            if parsed[0] != ipoc:
                st.wrong_ipoc += 1  # a stale answer to an earlier packet: not this cycle's
                continue
            st.replies += 1
            st.latencies_us.append((t_rx_ns - t_send_ns) / 1000.0)
            if self.cfg.stop_element is not None:
                self._reply_stop = _reply_stop(data, self.cfg.stop_element)
            return np.array(parsed[1])


def _above_the_process() -> None:
    """The IPO thread one SCHED_FIFO step above the rest of its process (the tracker stream, the
    world), when the process runs SCHED_FIFO: threads of equal FIFO priority on one CPU wait for
    each other to block, and a real KRC4's clock waits for nothing.  The calling thread only."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return
        prio = min(os.sched_getparam(0).sched_priority + 1, os.sched_get_priority_max(os.SCHED_FIFO))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as exc:
        log.warning("the IPO thread stays at its process's priority (%s)", exc)


def schedule_after_send(t0_s: float, behind_s: float) -> float:
    """The schedule's origin (its tick k is at ``t0_s + k·cycle``) after a packet is sent
    ``behind_s`` after its tick: moved on by that much if it is late, else as it was.

    We send late when our process woke up late (a stalled VM) or the last cycle's own work ran
    over; a real KRC4 never does.  The reply is due by the next tick.  Judged by the old
    schedule it would get only what is left of the cycle, and one miss would shorten the next
    window too (the wait for a reply that never came runs to the tick, our work comes after it):
    a sensor that answers in 3 ms would miss cycle after cycle once it missed one.  Moved on, the
    sensor always has a whole cycle from the packet.

    >>> schedule_after_send(10.0, 0.0001)  # on time: within the sleep's own tolerance
    10.0
    >>> t0 = schedule_after_send(10.0, 0.0015)  # 1.5 ms late: the next tick is a cycle away
    >>> round((t0 + 1 * 0.004) - (10.0 + 0.0015), 9)
    0.004
    """
    return t0_s + behind_s if behind_s > OWN_LATENESS_S else t0_s


def _sleep_until(deadline: float) -> None:
    """Sleep to within ~0.1 ms, then spin: the robot's clock does not drift with our scheduler.

    The spin is kept short because the emulator usually runs SCHED_FIFO, where a long spin would
    take the CPU from everything else on a 2-core test machine.
    """
    while True:
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            return
        if remaining > 0.00015:
            time.sleep(remaining - 0.0001)
