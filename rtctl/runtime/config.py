"""Typed configuration: one TOML file, given explicitly, validated at start.

Every section is a frozen dataclass with safe defaults, so ``rtctl run`` with no file talks to the
emulators on loopback.  Keys are checked strictly (unknown key → ConfigError naming it); each
section declares its ranges and rules in ``check()`` (rtctl/configcheck.py), and the whole tree is
checked in one pass: by :func:`load_config` for a file, by :meth:`Config.checked` for a config built
in code (the daemon calls it at start, so a ``replace()``-d section is checked too).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Literal

from rtctl.api import MAX_CLIENTS, MAX_REQUEST_BYTES, REQUEST_TIMEOUT_S
from rtctl.configcheck import InRange, Require, Rule, port, positive, validated
from rtctl.drivers.ads_tracker import AdsTrackerConfig
from rtctl.drivers.at960 import AT960Config
from rtctl.drivers.modbus_spindle import SpindleConfig
from rtctl.errors import ConfigError
from rtctl.pathread import DEFAULT_MAX_PATH_BYTES
from rtctl.runtime.configload import from_mapping
from rtctl.runtime.estimation import EstimatorConfig
from rtctl.runtime.interlocks import InterlockConfig
from rtctl.runtime.robotsetup import resolve_urdf, robot_model
from rtctl.runtime.rt import RtConfig
from rtctl.runtime.telemetry import MqttConfig

Pose6 = tuple[float, float, float, float, float, float]
IDENTITY: Pose6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

RSI_DEFAULT_PORT = 49152  # KUKA's examples


@dataclass(frozen=True)
class RsiConfig:
    """The daemon's RSI endpoint; must match the robot's RSI ethernet config (krl/)."""

    listen_host: str = "127.0.0.1"
    listen_port: int = RSI_DEFAULT_PORT
    robot_address: str = "127.0.0.1"  # only datagrams from this host are obeyed
    sentype: str = "ImFree"
    mode: Literal["relative", "absolute"] = "relative"  # RSI_ON(#RELATIVE) / (#ABSOLUTE)
    cycle_ms: Literal[4, 12] = 4  # IPO_FAST / IPO
    correction: Literal["cartesian", "joint"] = "cartesian"
    cartesian_element: str = "RKorr"
    joint_element: str = "AK"
    with_stop: bool = False  # send <Stop> (robot-side stop request) with every reply
    # With with_stop: Stop 1 once the path has been done this long (the robot has settled on its
    # last increment), and RSI_MOVECORR() returns on the robot (krl/README.md, "Ending the motion").
    stop_settle_ms: float = 200.0
    digital_out: str | None = None  # name of a digital-output element, if the config has one
    max_datagram_bytes: int = 2048
    # Each reply is computed this long before its packet is due and sent the moment the packet
    # has been checked (rtctl/runtime/prepared.py, docs/control.md); 0: computed on arrival.
    prepare_lead_ms: float = 1.0

    def check(self) -> list[Rule]:
        return [
            port("listen_port"),
            InRange("max_datagram_bytes", 1, 65507),  # a UDP datagram's largest payload (IPv4)
            # The timer is set 1 ms before the lead (rtctl/runtime/prepared.py): both must fit in a cycle.
            InRange("prepare_lead_ms", 0, self.cycle_ms - 1, hi_open=True, hi_key="{sec}cycle_ms - 1"),
            InRange("stop_settle_ms", 0, 10_000),
        ]


@dataclass(frozen=True)
class ControlConfig:
    """PID and motion. The PID form and units are in rtctl/runtime/pid.py and docs/control.md."""

    kp: float = 0.05  # per cycle (fraction of the error removed each cycle)
    ki: float = 0.3  # 1/(s·cycle)
    kd: float = 0.0  # s/cycle
    integral_limit_mm_s: float = 2.0
    integral_limit_deg_s: float = 1.0
    feedback: bool = True  # False: stream the path open-loop (what --dry-run sets)
    approach_speed_mm_s: float = 10.0  # robot start pose → path start
    accel_mm_s2: float = 20.0
    settle_tolerance_mm: float = 0.02  # error norm to leave the settle phase at the path start
    settle_time_s: float = 0.3  # ... held this long
    settle_timeout_s: float = 15.0  # not settled by then → hold with an alarm
    feed_scale: float = 1.0  # >1 speeds the path up (tests/quick demos only; reported)
    auto_resume: bool = False  # after a tracker re-lock, resume by itself once settled
    # Out of the material, base frame: where a spindle fault mid-cut backs the tool off the wall
    # (docs/spindle-modbus.md). The thesis cell's machined face has its normal along −Y.
    retract_normal_out: tuple[float, float, float] = (0.0, -1.0, 0.0)
    estimator: bool = True  # Kalman-filter the tracker samples (False: raw newest sample)
    estimator_lead_ms: float = 0.0  # predict this far past the packet's arrival (see docs/estimator.md)

    def check(self) -> list[Rule]:
        at_least_0 = ("kp", "ki", "kd", "integral_limit_mm_s", "integral_limit_deg_s", "settle_time_s")
        return [
            *(InRange(k, 0) for k in (*at_least_0, "estimator_lead_ms")),
            *positive("approach_speed_mm_s", "accel_mm_s2", "settle_tolerance_mm", "settle_timeout_s"),
            InRange("feed_scale", 0, 100, lo_open=True),
            # RetractPlan normalises it when a spindle fault comes: a zero vector has no direction.
            Require(
                "retract_normal_out",
                math.hypot(*self.retract_normal_out) > 1e-9,
                "must be a non-zero direction (base frame, out of the material)",
                self.retract_normal_out,
            ),
        ]


@dataclass(frozen=True)
class LimitsConfig:
    """Daemon-side correction limits (the robot's own POSCORR limits come on top)."""

    step_mm: float = 0.1  # per cycle and axis (25 mm/s at 4 ms)
    step_deg: float = 0.02  # per cycle and axis
    feedback_total_mm: float = 3.0  # |commanded − nominal path| per axis: more is a fault
    feedback_total_deg: float = 1.0
    envelope_mm: float = 150.0  # path must stay this close to the robot's pose at RSI_ON
    envelope_deg: float = 5.0
    # Newest sample older than this → hold. 1 kHz samples arrive every 1 ms; 20 ms (5 cycles) rides
    # out scheduler hiccups of a busy PC while the tool moves only ~0.03 mm at milling feeds.
    tracker_stale_ms: float = 20.0

    def check(self) -> list[Rule]:
        return positive(*(f.name for f in fields(self)))


@dataclass(frozen=True)
class FramesConfig:
    """Calibrated frames as poses (x y z mm, a b c deg). ``rtctl calibrate`` writes them."""

    T_base_tracker: Pose6 = IDENTITY  # tracker frame expressed in the robot base frame
    T_tool_probe: Pose6 = IDENTITY  # probe (T-Mac) frame expressed in the tool (TCP) frame
    # The part's frame in the base: a path file with ``frame part`` is taken through it once, when
    # loaded (rtctl/path_frames.py); paths in the base frame ignore it.
    part: Pose6 = IDENTITY
    # Who set these frames ("rtctl calibrate …" writes it); "": the uncalibrated defaults, and a
    # start with tracker feedback is refused (rtctl/runtime/frames_check.py).
    calibrated_by: str = ""
    # At start, the tracker's tool pose and the robot's own may differ this much (mm) at most:
    # more means wrong frames, a wrong tool or the wrong target, and the PID would chase it.
    max_pose_disagreement_mm: float = 5.0

    def check(self) -> list[Rule]:
        return [InRange("max_pose_disagreement_mm", 0.1, 100.0)]


@dataclass(frozen=True)
class TrackerLinkConfig:
    """Which tracker backend the loop reads, and that backend's own section."""

    backend: Literal["at960", "ads", "none"] = "at960"
    at960: AT960Config = field(default_factory=AT960Config)
    ads: AdsTrackerConfig = field(default_factory=AdsTrackerConfig)


@dataclass(frozen=True)
class RobotConfig:
    """The robot model: joint corrections (rsi.correction = "joint") and path checks need it.

    ``model``: "kr500" the shipped KR500-class URDF, "urdf" the file ``urdf`` names (a relative
    path is taken from the config file's directory), "none" no model.  The URDF itself is checked
    when the file is loaded (rtctl/runtime/robotsetup.py, docs/robot-model.md).
    """

    model: Literal["kr500", "urdf", "none"] = "kr500"
    tool_pose: Pose6 = (0.0, 0.0, 350.0, 0.0, 0.0, 0.0)  # T_flange_tool; calibrate on a real cell
    check_paths: bool = True  # reachability / joint limits / singularities before a path starts
    urdf: str = ""  # with model = "urdf": the robot's URDF file
    base_link: str = ""  # "": the link "base" if the URDF has one (REP-199), else its root link
    tip_link: str = ""  # "": the link "tool0" if the URDF has one, else "flange"
    # Six [lo, hi] pairs, degrees, A1..A6: the cell's joint limits, inside the URDF's; (): the URDF's.
    joint_limits_deg: tuple[tuple[float, float], ...] = ()
    # Six values, N·m/rad: the model's compliance (C = J K⁻¹ Jᵀ); (): the KR500 figures with the
    # shipped model, none otherwise.  Nothing in the daemon uses the compliance.
    joint_stiffness_nm_per_rad: tuple[float, ...] = ()

    def check(self) -> list[Rule]:
        lims, k = self.joint_limits_deg, self.joint_stiffness_nm_per_rad
        unused = ("base_link", "tip_link", "joint_limits_deg", "joint_stiffness_nm_per_rad")
        return [
            Require(
                "urdf",
                (self.model == "urdf") == bool(self.urdf),
                f"a URDF file goes with {{sec}}model = 'urdf' and only with it (model {self.model!r})",
                self.urdf,
            ),
            *(
                Require(
                    key,
                    self.model != "none" or not getattr(self, key),
                    "{sec}model = 'none' has no model to apply it to",
                    getattr(self, key),
                )
                for key in unused
            ),
            Require(
                "joint_limits_deg",
                len(lims) in (0, 6),
                "must be 6 [lo, hi] pairs, A1..A6",
                [list(p) for p in lims],
            ),
            *(
                Require(f"joint_limits_deg[{i}]", lo < hi, f"A{i + 1} needs lo < hi, degrees", [lo, hi])
                for i, (lo, hi) in enumerate(lims)
            ),
            Require(
                "joint_stiffness_nm_per_rad", len(k) in (0, 6), "must be 6 positive values, N·m/rad", [*k]
            ),
            InRange("joint_stiffness_nm_per_rad", 0, lo_open=True),
        ]


@dataclass(frozen=True)
class SpindleLinkConfig:
    """``[spindle]``: backend and the speed the daemon commands before a path starts."""

    backend: Literal["modbus", "none"] = "none"
    rpm: float = 1000.0  # the thesis's spindle speed
    modbus: SpindleConfig = field(default_factory=SpindleConfig)

    def check(self) -> list[Rule]:
        return [InRange("rpm", 0, self.modbus.max_rpm, lo_open=True, hi_key="{sec}modbus.max_rpm")]


@dataclass(frozen=True)
class ApiConfig:
    """``[api]``: the control socket, and the bounds on what a request may make the daemon do."""

    socket: str = ""  # "" → $RTCTL_SOCKET, $RUNTIME_DIRECTORY/rtctl.sock or /tmp/rtctl-<uid>.sock
    mode: int = 0o660  # owner and group only: operators are in the daemon's group
    # Where ``load`` may read path files, subdirectories included, relative ones under the data
    # directory (rtctl/runtime/datadir.py); empty: <data>/paths (the service's
    # $STATE_DIRECTORY/paths, or --data-dir's), else the daemon's working directory and its
    # --path file's.
    path_dirs: tuple[str, ...] = ()
    max_path_bytes: int = DEFAULT_MAX_PATH_BYTES  # bytes; a larger file is refused unread
    # One request is one line of JSON: longer is refused before it is buffered whole (bytes) ...
    max_request_bytes: int = MAX_REQUEST_BYTES
    # ... and must arrive whole within this long of the connection (or the previous reply), and
    # its reply be taken within as long again: a stalled client is hung up on (seconds).
    request_timeout_s: float = REQUEST_TIMEOUT_S
    max_clients: int = MAX_CLIENTS  # connections at once; more are answered "busy" and closed

    def check(self) -> list[Rule]:
        # The socket commands the robot: a bit for "other" would let any local user do so, and a
        # value outside 0..0o777 is not a file mode at all (``mode = 660`` in decimal is 0o1224).
        mode = self.mode
        return [
            *positive("max_path_bytes", "max_request_bytes", "request_timeout_s", "max_clients"),
            Require(
                "mode",
                0 <= mode <= 0o777,
                f"not a permission value 0o000..0o777; write it in octal, e.g. 0o660"
                f" (got {mode} = {oct(mode)})",
            ),
            Require(
                "mode", not mode & 0o007, f"must grant nothing to other users, e.g. 0o660 (got {oct(mode)})"
            ),
        ]


@dataclass(frozen=True)
class RecorderConfig:
    enabled: bool = True
    # relative: under the data directory (rtctl/runtime/datadir.py), never the working directory alone
    directory: str = "recordings"
    flush_interval_s: float = 0.1

    def check(self) -> list[Rule]:
        return positive("flush_interval_s")


@dataclass(frozen=True)
class Config:
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    rsi: RsiConfig = field(default_factory=RsiConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    tracker: TrackerLinkConfig = field(default_factory=TrackerLinkConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    spindle: SpindleLinkConfig = field(default_factory=SpindleLinkConfig)
    interlock: InterlockConfig = field(default_factory=InterlockConfig)
    mqtt: MqttConfig = field(default_factory=MqttConfig)
    rt: RtConfig = field(default_factory=RtConfig)
    api: ApiConfig = field(default_factory=ApiConfig)

    def check(self) -> list[Rule]:
        joint_without_model = self.rsi.correction == "joint" and self.robot.model == "none"
        return [
            Require(
                "rsi.correction",
                not joint_without_model,
                "'joint' needs a robot model (robot.model)",
                "joint",
            )
        ]

    def checked(self, where: str = "config built in code") -> Config:
        """This config if every section's rules hold, else a ConfigError naming the dotted key."""
        return validated(self, where=where)


def load_config(file: Path | str | None) -> Config:
    """Read ``file`` (None → all defaults) and validate every key."""
    if file is None:
        return Config()
    file = Path(file)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{file}: cannot read: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{file}: not UTF-8 text: {exc}") from exc
    except ValueError as exc:
        # TOMLDecodeError, and also the bare ValueError tomllib lets through for an integer
        # longer than Python's int() digit limit (4300 digits).
        raise ConfigError(f"{file}: not valid TOML: {exc}") from exc
    except RecursionError as exc:  # tomllib recurses once per nested array or inline table
        raise ConfigError(f"{file}: not valid TOML: nested too deeply") from exc
    cfg = validated(from_mapping(Config, data, where=str(file)), where=str(file))
    if cfg.robot.urdf:
        cfg = replace(cfg, robot=replace(cfg.robot, urdf=resolve_urdf(cfg.robot, file)))
    r = cfg.robot
    if r.model == "urdf" or r.joint_limits_deg or r.base_link or r.tip_link:
        robot_model(r, where=str(file))  # the URDF, its chain, the limits: refused now, not at arm
    return cfg
