"""The robot side of RSI as files: the ETHERNET object's XML config and the KRL program's RSI_ON.

``rtctl rsi check-config FILE`` reads a robot's ETHERNET config (``krl/*_ethernet.xml`` or the
cell's own) and says whether it agrees with rtctl's ``[rsi]``; the KRC4 emulator configures itself
from the same files (``rtctl sim krc4 --rsi-config``, sim/krc4_config.py).  The XML's structure is
KUKA's (``ROOT/CONFIG`` with ``IP_NUMBER``, ``PORT``, ``SENTYPE``, ``ONLYSEND``; ``SEND`` and
``RECEIVE`` → ``ELEMENTS`` → ``ELEMENT TAG TYPE INDX [HOLDON]``), as in KUKA's example config that
public RSI clients ship (e.g. ros-industrial/kuka_experimental, ``krl/KR_C4/RSI_EthernetConfig.xml``).

The XML does not say ``#RELATIVE`` or ``#ABSOLUTE`` nor the sensor cycle: those are arguments of
``RSI_ON`` in the KRL program, so :func:`parse_krl` reads them from the ``.src``.  Every error names
the file, the line and the element or attribute (:class:`~rtctl.errors.InputError`).
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal
from xml.parsers import expat

from rtctl.errors import InputError

TYPES = ("BOOL", "STRING", "LONG", "DOUBLE")  # KUKA's example config lists these four
MAX_CHANNEL = 64  # ETHERNET object: at most 64 inputs and 64 outputs
CART = ("X", "Y", "Z", "A", "B", "C")
JOINT = ("A1", "A2", "A3", "A4", "A5", "A6")
IPO_CYCLE_MS = {"IPO_FAST": 4, "IPO": 12}


@dataclass
class _Node:
    tag: str
    attrs: dict[str, str]
    line: int
    text: str = ""
    children: list[_Node] = field(default_factory=list)

    def child(self, tag: str) -> _Node | None:
        return next((c for c in self.children if c.tag == tag), None)


@dataclass(frozen=True)
class Element:
    """One ``<ELEMENT>`` of the SEND or RECEIVE list."""

    tag: str  # "RKorr.X", "DEF_RIst", "Stop"
    type: str  # BOOL, STRING, LONG, DOUBLE
    indx: str  # "INTERNAL" or the ETHERNET object's channel "1".."64"
    holdon: int | None  # RECEIVE: 1 repeats the last value on a missed reply, 0 uses 0
    line: int

    @property
    def group(self) -> str:
        """The element on the wire: ``RKorr.X`` is attribute X of ``<RKorr>``; ``DEF_RIst`` is ``<RIst>``."""
        name = self.tag.split(".", 1)[0]
        return name[4:] if self.indx == "INTERNAL" and name.startswith("DEF_") else name

    @property
    def key(self) -> str | None:
        return self.tag.split(".", 1)[1] if "." in self.tag else None


@dataclass(frozen=True)
class EthernetConfig:
    """A parsed ETHERNET config: where the robot sends, and what goes each way."""

    source: str
    ip_number: str  # the sensor PC's address: where the robot sends
    port: int
    sentype: str  # comes back as <Sen Type="...">
    onlysend: bool  # TRUE: the robot expects no reply (no corrections possible)
    send: tuple[Element, ...]
    receive: tuple[Element, ...]

    def receive_group(self, name: str) -> dict[str, Element]:
        """The RECEIVE elements of wire element ``name``, by attribute (``{"X": RKorr.X, ...}``)."""
        return {e.key: e for e in self.receive if e.group == name and e.key is not None}

    def find(self, tag: str) -> Element | None:
        return next((e for e in self.receive if e.tag == tag), None)

    def correction(self) -> tuple[Literal["cartesian", "joint"], str]:
        """The one RECEIVE element that carries six corrections: ("cartesian", "RKorr") or ("joint", "AK")."""
        found: list[tuple[Literal["cartesian", "joint"], str]] = []
        for name in dict.fromkeys(e.group for e in self.receive):
            keys = set(self.receive_group(name))
            if keys == set(CART):
                found.append(("cartesian", name))
            elif keys == set(JOINT):
                found.append(("joint", name))
        if len(found) != 1:
            what = "none" if not found else ", ".join(n for _k, n in found)
            raise InputError(
                f"RECEIVE: expected one correction element with X Y Z A B C (POSCORR) or A1..A6 "
                f"(AXISCORR), found {what}",
                source=self.source,
            )
        return found[0]


def _tree(text: str, source: str) -> _Node:
    """Elements with their line numbers (comments and the declaration are skipped)."""
    stack: list[_Node] = []
    root: list[_Node] = []
    p = expat.ParserCreate()

    def start(tag: str, attrs: dict[str, str]) -> None:
        node = _Node(tag, attrs, p.CurrentLineNumber)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def end(_tag: str) -> None:
        stack.pop()

    def chars(data: str) -> None:
        if stack:
            stack[-1].text += data

    p.StartElementHandler = start
    p.EndElementHandler = end
    p.CharacterDataHandler = chars
    try:
        p.Parse(text, True)
    except expat.ExpatError as exc:
        msg = expat.errors.messages[exc.code]
        raise InputError(
            f"column {exc.offset + 1}: not well-formed XML: {msg}", source=source, line=exc.lineno
        ) from None
    return root[0]


def _text(parent: _Node, tag: str, source: str) -> tuple[str, int]:
    node = parent.child(tag)
    if node is None or not node.text.strip():
        raise InputError(f"<{parent.tag}> lacks <{tag}>", source=source, line=parent.line)
    return node.text.strip(), node.line


def _elements(root: _Node, section: str, source: str) -> tuple[Element, ...]:
    sec = root.child(section)
    lst = sec.child("ELEMENTS") if sec is not None else None
    if sec is None or lst is None:
        raise InputError(f"<ROOT> lacks <{section}><ELEMENTS>", source=source, line=root.line)
    out: list[Element] = []
    for node in lst.children:
        if node.tag != "ELEMENT":
            raise InputError(
                f"<{section}><ELEMENTS> holds <{node.tag}>, expected <ELEMENT>", source=source, line=node.line
            )
        attrs = {}
        for name in ("TAG", "TYPE", "INDX"):
            if not node.attrs.get(name):
                raise InputError(
                    f"<ELEMENT> in {section} lacks attribute {name}", source=source, line=node.line
                )
            attrs[name] = node.attrs[name]
        tag, typ, indx = attrs["TAG"], attrs["TYPE"], attrs["INDX"]
        where = f'<ELEMENT TAG="{tag}"> in {section}'
        if typ not in TYPES:
            raise InputError(
                f"{where}: TYPE must be one of {', '.join(TYPES)}", source=source, line=node.line, value=typ
            )
        if indx != "INTERNAL" and not (indx.isdigit() and 1 <= int(indx) <= MAX_CHANNEL):
            raise InputError(
                f"{where}: INDX must be INTERNAL or a channel 1..{MAX_CHANNEL}",
                source=source,
                line=node.line,
                value=indx,
            )
        holdon_raw = node.attrs.get("HOLDON")
        if holdon_raw is not None and holdon_raw not in ("0", "1"):
            raise InputError(
                f"{where}: HOLDON must be 0 or 1", source=source, line=node.line, value=holdon_raw
            )
        for e in out:
            if e.tag == tag:
                raise InputError(
                    f"{where}: TAG repeated (first on line {e.line})", source=source, line=node.line
                )
            if indx != "INTERNAL" and e.indx == indx:
                raise InputError(
                    f"{where}: INDX {indx} is already {e.tag}'s (line {e.line})",
                    source=source,
                    line=node.line,
                )
        out.append(Element(tag, typ, indx, None if holdon_raw is None else int(holdon_raw), node.line))
    return tuple(out)


def parse_ethernet_config(file: Path | str) -> EthernetConfig:
    """Read and check a robot's ETHERNET config; InputError naming file, line and field if wrong."""
    source = str(file)
    try:
        text = Path(file).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", source=source) from None
    root = _tree(text, source)
    if root.tag != "ROOT":
        raise InputError(f"root element is <{root.tag}>, expected <ROOT>", source=source, line=root.line)
    cfg = root.child("CONFIG")
    if cfg is None:
        raise InputError("<ROOT> lacks <CONFIG>", source=source, line=root.line)
    ip, ip_line = _text(cfg, "IP_NUMBER", source)
    try:
        ipaddress.ip_address(ip)
    except ValueError:
        raise InputError("<IP_NUMBER>: not an IP address", source=source, line=ip_line, value=ip) from None
    port_raw, port_line = _text(cfg, "PORT", source)
    if not port_raw.isdigit() or not 0 < int(port_raw) < 65536:
        raise InputError("<PORT>: must be a UDP port 1..65535", source=source, line=port_line, value=port_raw)
    sentype, st_line = _text(cfg, "SENTYPE", source)
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", sentype):
        raise InputError(
            "<SENTYPE>: not a valid XML attribute value for Type", source=source, line=st_line, value=sentype
        )
    onlysend, os_line = _text(cfg, "ONLYSEND", source)
    if onlysend.upper() not in ("TRUE", "FALSE"):
        raise InputError("<ONLYSEND>: must be TRUE or FALSE", source=source, line=os_line, value=onlysend)
    return EthernetConfig(
        source,
        ip,
        int(port_raw),
        sentype,
        onlysend.upper() == "TRUE",
        _elements(root, "SEND", source),
        _elements(root, "RECEIVE", source),
    )


@dataclass(frozen=True)
class KrlRsi:
    """What a KRL program's ``RSI_ON`` says: the correction mode and the sensor cycle."""

    source: str
    mode: Literal["relative", "absolute"]
    cycle_ms: int  # 4 (#IPO_FAST, also when the argument is left out) or 12 (#IPO)
    line: int  # of the (first) RSI_ON
    context: str | None  # RSI_CREATE's first argument


_RSI_ON = re.compile(r"\bRSI_ON\s*\(\s*#(RELATIVE|ABSOLUTE)\s*(?:,\s*#(IPO_FAST|IPO)\b)?", re.IGNORECASE)
_RSI_CREATE = re.compile(r'\bRSI_CREATE\s*\(\s*"([^"]*)"', re.IGNORECASE)


def parse_krl(file: Path | str) -> KrlRsi:
    """The ``RSI_ON(#RELATIVE|#ABSOLUTE[, #IPO_FAST|#IPO])`` of a ``.src`` (comments ignored).

    A program may switch RSI on more than once (``krl/rtctl_capture.src``: once per pose); the
    daemon runs one mode and one cycle, so every call must say the same, and one that does not is
    refused with both lines named.
    """
    source = str(file)
    try:
        lines = Path(file).read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read: {exc}", source=source) from None
    calls: list[tuple[int, str, int]] = []  # (line, mode, cycle_ms) of each RSI_ON
    context = None
    for n, raw in enumerate(lines, start=1):
        code = raw.split(";", 1)[0]  # KRL comments run from ';' to the end of the line
        for m in _RSI_ON.finditer(code):
            calls.append((n, m.group(1).lower(), IPO_CYCLE_MS[(m.group(2) or "IPO_FAST").upper()]))
        if context is None and (c := _RSI_CREATE.search(code)):
            context = c.group(1)
    if not calls:
        raise InputError("expected an RSI_ON(#RELATIVE|#ABSOLUTE[, #IPO_FAST|#IPO]), found 0", source=source)
    n, mode, cycle_ms = calls[0]
    for other, other_mode, other_cycle in calls[1:]:
        if (other_mode, other_cycle) != (mode, cycle_ms):
            raise InputError(
                f"RSI_ON says {other_mode}, {other_cycle} ms, but the one on line {n} says {mode}, "
                f"{cycle_ms} ms: the daemon runs one mode and one cycle",
                source=source,
                line=other,
            )
    return KrlRsi(source, "relative" if mode == "relative" else "absolute", cycle_ms, n, context)


def paired_program(xml: Path) -> Path | None:
    """The kit's naming: ``krl/rtctl_relative_ethernet.xml`` belongs to ``krl/rtctl_relative.src``."""
    stem = xml.name.removesuffix(".xml").removesuffix("_ethernet")
    src = xml.with_name(stem + ".src")
    return src if src.is_file() else None
