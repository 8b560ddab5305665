"""How a config section says what it accepts, and the one function that checks a section tree.

Every config section (a frozen dataclass: ``[rsi]``, ``[tracker.at960]``, ...) declares its rules
in a ``check()`` method that returns them: :class:`InRange` for a number's range (the bounds may
come from the section's other fields), :class:`Require` for anything across fields.  Nothing is
checked when a section is built; :func:`validated` walks a section and every section inside it,
children first, and raises a :class:`~rtctl.errors.ConfigError` for the first broken rule in one
form, whether the section came from a TOML file or was built in code::

    rtctl.toml: rsi.prepare_lead_ms: must be in [0, rsi.cycle_ms - 1 = 3) (got 5.0)

(file, dotted key, rule, value).  A rule's text names a sibling key as ``{sec}name``, which becomes
the sibling's dotted key.  The drivers' sections use it too, so it sits beside the error tree and
not in the runtime.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, TypeVar

from rtctl.errors import ConfigError

T = TypeVar("T")

_UNSHOWN = object()  # Require.value when the value must not be echoed (a password) or is not one


def _num(x: float) -> str:
    """A bound as an operator writes it.

    >>> _num(3.0), _num(0.05), _num(65535), _num(1e-05)
    ('3', '0.05', '65535', '1e-05')
    """
    return str(x) if isinstance(x, int) else f"{x:.6g}"


@dataclass(frozen=True, slots=True)
class InRange:
    """``key`` (a number, or each number of a tuple) within the bounds; ``None``: no bound there.

    ``lo_key``/``hi_key`` name the field (``{sec}``-style, or an expression of it) a bound comes
    from, shown beside its value.

    >>> InRange("port", 1, 65535).rule("rsi.")
    'must be in [1, 65535]'
    >>> InRange("lead_ms", 0, 3.0, hi_open=True, hi_key="{sec}cycle_ms - 1").rule("rsi.")
    'must be in [0, rsi.cycle_ms - 1 = 3)'
    >>> InRange("timeout_s", 0, lo_open=True).rule("")
    'must be > 0'
    """

    key: str  # the field's name in its section
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    lo_key: str = ""
    hi_key: str = ""

    def _bound(self, v: float, name: str, sec: str) -> str:
        return f"{name.replace('{sec}', sec)} = {_num(v)}" if name else _num(v)

    def rule(self, sec: str) -> str:
        if self.lo is not None and self.hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            lo, hi = self._bound(self.lo, self.lo_key, sec), self._bound(self.hi, self.hi_key, sec)
            return f"must be in {left}{lo}, {hi}{right}"
        if self.lo is not None:
            return f"must be {'>' if self.lo_open else '>='} {self._bound(self.lo, self.lo_key, sec)}"
        if self.hi is not None:
            return f"must be {'<' if self.hi_open else '<='} {self._bound(self.hi, self.hi_key, sec)}"
        return "must be a number"

    def holds(self, v: object) -> bool:
        """Whether one value is a finite number inside the bounds (NaN and infinity never are).

        >>> r = InRange("x", 0, 1, hi_open=True)
        >>> r.holds(0), r.holds(1), r.holds(float("nan")), r.holds(True), InRange("x", 0).holds(float("inf"))
        (True, False, False, False, False)
        """
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            return False
        if self.lo is not None and not (v > self.lo if self.lo_open else v >= self.lo):
            return False
        return self.hi is None or (v < self.hi if self.hi_open else v <= self.hi)

    def broken(self, value: object) -> Iterator[tuple[str, object]]:
        """(key, value) of each value out of range: the field's, or ``key[i]`` of a tuple's."""
        if isinstance(value, tuple):
            for i, v in enumerate(value):
                if not self.holds(v):
                    yield f"{self.key}[{i}]", v
        elif not self.holds(value):
            yield self.key, value


@dataclass(frozen=True, slots=True)
class Require:
    """A rule across fields: unless ``ok``, the error names ``key`` (``{sec}``-relative) and says
    ``rule``, showing ``value`` unless it is left out (a password is never echoed)."""

    key: str
    ok: bool
    rule: str
    value: object = _UNSHOWN


Rule = InRange | Require


def positive(*keys: str) -> list[Rule]:
    """Each key a number > 0."""
    return [InRange(k, 0, lo_open=True) for k in keys]


def port(key: str) -> InRange:
    """A TCP or UDP port number."""
    return InRange(key, 1, 65535)


def backoff(min_s: float) -> list[Rule]:
    """``reconnect_min_s`` > 0 and ``reconnect_max_s`` >= it (drivers/link.py, Backoff)."""
    return [
        InRange("reconnect_min_s", 0, lo_open=True),
        InRange("reconnect_max_s", min_s, lo_key="{sec}reconnect_min_s"),
    ]


def sections(obj: object, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted prefix, section) of ``obj`` and of every section inside it, children first."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            yield from sections(v, f"{prefix}{f.name}.")
    yield prefix, obj


def problems(obj: object, prefix: str = "") -> Iterator[tuple[str, str, object]]:
    """(dotted key, rule, value) of every rule broken in ``obj``'s tree; value may be unshown."""
    for sec, section in sections(obj, prefix):
        try:
            rules: Iterable[Rule] = list(section.check()) if hasattr(section, "check") else ()
        except (TypeError, ValueError) as exc:  # a section built in code with a value of the wrong type
            yield sec.rstrip(".") or "<top>", f"cannot be checked: {exc}", _UNSHOWN
            continue
        for r in rules:
            if isinstance(r, InRange):
                for key, v in r.broken(getattr(section, r.key)):
                    yield sec + key, r.rule(sec), v
            elif not r.ok:
                yield sec + r.key, r.rule.replace("{sec}", sec), r.value


def validated(obj: T, *, where: str | None = None, prefix: str = "") -> T:
    """``obj`` if every rule of its tree holds, else a ConfigError for the first broken one.

    ``where`` is the file (or what else the config came from); ``prefix`` the dotted key of
    ``obj`` itself when it is one section (``"tracker.at960"``), empty for a whole config.
    """
    for key, rule, v in problems(obj, f"{prefix}." if prefix else ""):
        got = "" if v is _UNSHOWN else f" (got {v!r})"
        raise ConfigError(f"{where + ': ' if where else ''}{key}: {rule}{got}")
    return obj
