"""Coverage-guided fuzzing of every parser with atheris (libFuzzer), time-boxed.

::

    .venv/bin/pip install atheris          # not a project dependency: a CI/bench tool
    .venv/bin/python tests/fuzz/atheris_parsers.py -max_total_time=60 [-seed=1] [--strict]

The first input byte picks the parser (RSI datagram, RSI link + controller, tracker line, path
file, config file, point cloud, calibration pairs, recording); the rest is its input.  Anything but
the parser's documented error (rtctl/errors.py) is a crash: libFuzzer stops and writes the input to
``crash-*``.  Bugs already reported (``KNOWN``) are tolerated and printed once, so the run keeps
looking for new ones; ``--strict`` tolerates nothing (use it once the fixes are in).
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import replace

import atheris

# Only rtctl is instrumented: instrumenting numpy/scipy/pinocchio takes minutes and finds nothing
# of ours.
with atheris.instrument_imports(include=["rtctl"]):
    from rtctl.calibration import read_pairs_csv
    from rtctl.compensation.measure import parse_point_cloud
    from rtctl.drivers.at960 import parse_sample_line
    from rtctl.drivers.rsi import RsiLink, builder_for
    from rtctl.drivers.rsi_protocol import extract_ipoc, parse_robot
    from rtctl.errors import (
        CalibrationError,
        ConfigError,
        InputError,
        PathFileError,
        PointCloudError,
        ProtocolError,
    )
    from rtctl.path import parse_path
    from rtctl.recording import load_recording
    from rtctl.runtime.config import Config, load_config
    from rtctl.runtime.control import Controller
    from rtctl.runtime.prepared import ReplyPreparer

STRICT = "--strict" in sys.argv
if STRICT:
    sys.argv.remove("--strict")

# (parser, exception type) pairs reported as bugs and not fixed yet. None at present: what the
# first runs found (Unicode and over-long digits in RSI and tracker numbers, non-UTF-8 config and
# pairs files, tomllib's 4300-digit limit, torn and garbled recordings) is fixed, each with a
# regression test in tests/fuzz/test_*_fuzz.py.
KNOWN: set[tuple[str, type[BaseException]]] = set()
_seen: set[tuple[str, type[BaseException]]] = set()

_dir = tempfile.mkdtemp(prefix="rtctl-atheris-")
_file = os.path.join(_dir, "input")


def _to_file(data: bytes) -> str:
    with open(_file, "wb") as f:
        f.write(data)
    return _file


class _Transport:
    def __init__(self) -> None:
        self.sent = 0

    def sendto(self, data: bytes, addr: object) -> None:
        self.sent += 1

    def get_extra_info(self, name: str) -> object:
        return ("127.0.0.1", 0)


def _make_link() -> tuple[RsiLink, _Transport]:
    cfg = Config()
    cfg = replace(
        cfg,
        control=replace(cfg.control, feedback=False),
        robot=replace(cfg.robot, model="none"),
    )
    ctl = Controller(cfg, None)
    builder = builder_for("ImFree", "cartesian", "RKorr", "AK", False, None)
    link = RsiLink("127.0.0.1", 0, "127.0.0.1", ReplyPreparer(ctl, builder, 0.0), builder)
    tr = _Transport()
    link._transport = tr  # type: ignore[assignment,unused-ignore]
    return link, tr


_link, _tr = _make_link()


def _rsi(data: bytes) -> None:
    try:
        parse_robot(data)
    except ProtocolError:
        pass
    extract_ipoc(data)


def _link_target(data: bytes) -> None:
    n, no_ipoc = _tr.sent, _link.counters.no_ipoc
    _link._on_datagram(data, ("127.0.0.1", 49152))  # must never raise: it is the socket's callback
    # One answer per packet with a readable IPOC; none (and counted) for one without.
    answered = _tr.sent - n
    assert answered + (_link.counters.no_ipoc - no_ipoc) == 1, "not exactly one answer or one count"
    assert _link.counters.handler_errors == 0


def _tracker(data: bytes) -> None:
    r = parse_sample_line(data, 0.0)
    assert isinstance(r, str) or r.seq >= 0


def _expect(err: type[Exception], fn: Callable[[], object]) -> None:
    try:
        fn()
    except err:
        pass


TARGETS: list[tuple[str, Callable[[bytes], None]]] = [
    ("rsi", _rsi),
    ("link", _link_target),
    ("tracker", _tracker),
    ("path", lambda d: _expect(PathFileError, lambda: parse_path(d.decode("utf-8", "replace")))),
    ("config", lambda d: _expect(ConfigError, lambda: load_config(_to_file(d)))),
    ("cloud", lambda d: _expect(PointCloudError, lambda: parse_point_cloud(d.decode("utf-8", "replace")))),
    ("pairs", lambda d: _expect(CalibrationError, lambda: read_pairs_csv(_to_file(d)))),
    ("recording", lambda d: _expect(InputError, lambda: load_recording(_to_file(d)))),
]


def one_input(data: bytes) -> None:
    if not data:
        return
    name, fn = TARGETS[data[0] % len(TARGETS)]
    try:
        fn(data[1:])
    except Exception as exc:
        key = next((k for k in KNOWN if k[0] == name and isinstance(exc, k[1])), None)
        if STRICT or key is None:
            raise
        if key not in _seen:
            _seen.add(key)
            print(f"known bug hit: {name}: {type(exc).__name__}: {str(exc)[:100]}", flush=True)


def _seeds() -> str:
    """A corpus of one valid input per target, so the mutations start from real messages."""
    from rtctl.examples import thesis_cut_path
    from rtctl.path import format_path
    from rtctl.runtime.recorder import HEADER

    rob = (
        b'<Rob TYPE="KUKA"><RIst X="1470.0" Y="-25.0" Z="830.0" A="0.0" B="0.0" C="180.0" />'
        b'<RSol X="1470.0" Y="-25.0" Z="830.0" A="0.0" B="0.0" C="180.0" />'
        b'<AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="45.0" A6="0.0" />'
        b'<ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="45.0" A6="0.0" />'
        b'<Delay D="0" /><IPOC>1000</IPOC></Rob>'
    )
    valid = {
        "rsi": rob,
        "link": rob,
        "tracker": b"S 1 1000 2500.0123 -150.0041 812.3379 1.0 0.0 0.0 0.0 0",
        "path": format_path(thesis_cut_path()).encode(),
        "config": b'[rsi]\nlisten_port = 49152\nmode = "relative"\n[control]\nkp = 0.05\n',
        "cloud": b"x,y,z\n" + b"".join(b"%d,%d,0.5\n" % (i, i * i) for i in range(12)),
        "pairs": b"robot_x_mm,robot_y_mm,robot_z_mm,tracker_x_mm,tracker_y_mm,tracker_z_mm\n1,2,3,4,5,6\n",
        "recording": (HEADER + "1000,1,2,running,cut,0," + ",".join(["0.1"] * 24) + ",0,100,7,0\n").encode(),
    }
    corpus = os.path.join(_dir, "seeds")
    os.makedirs(corpus, exist_ok=True)
    for i, (name, _fn) in enumerate(TARGETS):
        with open(os.path.join(corpus, name), "wb") as f:
            f.write(bytes([i]) + valid[name])
    return corpus


def main() -> None:
    logging.disable(logging.CRITICAL)  # the link's rate-limited warnings are noise at 1000 exec/s
    argv = list(sys.argv)
    if not any(not a.startswith("-") for a in argv[1:]):
        argv.append(_seeds())
    if not any(a.startswith("-artifact_prefix=") for a in argv):
        # Crash inputs go next to the scratch files, not into the working tree; the path is printed.
        argv.append(f"-artifact_prefix={_dir}/")
    atheris.Setup(argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
