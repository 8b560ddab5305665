"""End mill, cutting conditions and the engagement geometry of a peripheral cut.

Frames and angles (used by the whole planner)
---------------------------------------------
The *cut frame* is the robot base frame of the thesis cell: X along the feed, Y into the material
(cutting deeper = tool moves +Y), Z along the tool from the tip toward the spindle.  The tool tip sits
at the bottom of the cut; ``z`` on the tool is measured up from the tip.

The immersion angle ``phi`` follows Altintas (Manufacturing Automation, ch. 2): the undeformed chip
is ``h = c sin(phi)`` with ``c`` the feed per tooth.  Up (conventional) milling cuts from
``phi = 0`` (the finished surface, h = 0) to ``phi = kappa``; climb (down) milling from
``phi = pi - kappa`` (the uncut face, h at its largest) to ``phi = pi`` (the finished surface), where
``kappa = arccos(1 - 2 a_e / D)`` is the angular width of the cut.  The surface is generated where
h = 0.  Higher disks of a helical flute lag behind the tip by ``psi(z) = 2 z tan(beta) / D``.

Worked example (the thesis cut, section 4.2): D = 25.4 mm, a_e = 1 mm, a_p = 35 mm, beta = 30 deg,
4 flutes.

>>> g = engagement(EndMill(), CutConditions())
>>> round(g.kappa_deg, 2), round(g.helix_lag_deg, 2), round(g.tooth_engagement_deg, 1)
(22.89, 91.16, 114.1)
>>> round(g.overlap_deg, 1), round(g.full_engagement_axial_mm, 2), round(g.contact_width_mm, 2)
(24.1, 8.79, 4.94)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from rtctl.errors import InputError

MillingMode = Literal["climb", "up"]


def _check(ok: bool, message: str, field: str, value: object, source: str) -> None:
    if not ok:
        raise InputError(message, source=source, field=field, value=value)


def _finite(v: float) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


@dataclass(frozen=True)
class EndMill:
    """A square helical end mill. Defaults: the thesis's 25.4 mm 4-flute 30° HSS end mill.

    ``runout_mm`` is the radial offset of the tool axis from the spindle axis (parallel runout) and
    ``runout_phase_deg`` the angle of that offset from flute 0; both zero in the thesis (§4.2).
    """

    diameter_mm: float = 25.4
    flutes: int = 4
    helix_deg: float = 30.0
    runout_mm: float = 0.0
    runout_phase_deg: float = 0.0

    def validate(self, source: str = "<input>") -> None:
        _check(
            _finite(self.diameter_mm) and self.diameter_mm > 0,
            "must be > 0",
            "diameter_mm",
            self.diameter_mm,
            source,
        )
        _check(
            isinstance(self.flutes, int) and 1 <= self.flutes <= 32,
            "must be an integer 1..32",
            "flutes",
            self.flutes,
            source,
        )
        _check(
            _finite(self.helix_deg) and 0 <= self.helix_deg < 70,
            "must be in [0, 70) deg",
            "helix_deg",
            self.helix_deg,
            source,
        )
        _check(
            _finite(self.runout_mm) and 0 <= self.runout_mm < 0.1 * self.diameter_mm,
            "must be >= 0 and well below the radius",
            "runout_mm",
            self.runout_mm,
            source,
        )
        _check(
            _finite(self.runout_phase_deg),
            "must be finite",
            "runout_phase_deg",
            self.runout_phase_deg,
            source,
        )

    @property
    def radius_mm(self) -> float:
        return 0.5 * self.diameter_mm

    @property
    def pitch_rad(self) -> float:
        return 2.0 * math.pi / self.flutes


def runout_from_dial(
    readings_mm: list[float] | tuple[float, ...], source: str = "<input>"
) -> tuple[float, float]:
    """(runout_mm, runout_phase_deg) from a dial test indicator's reading on each flute's tip, the
    tool turned by hand in the spindle: ``readings_mm[k]`` of flute ``k``, the flutes numbered so
    that flute ``k + 1`` is the one *ahead* of flute ``k`` in the cut (it reaches the indicator
    one pitch of rotation before flute ``k``).  The first harmonic of the readings is the parallel
    runout (:class:`EndMill`); the rest (flute grinding, the reading's own error) it leaves out.

    >>> r, ph = runout_from_dial([0.012, 0.0, -0.012, 0.0])   # flute 0 the largest
    >>> round(r, 4), abs(round(ph, 1))
    (0.012, 0.0)
    >>> r, ph = runout_from_dial([0.0, 0.01, 0.0, -0.01])     # flute 1 the largest: 90 deg
    >>> round(r, 4), round(ph % 360.0, 1)
    (0.01, 90.0)
    """
    n = len(readings_mm)
    _check(n >= 2, "needs one reading per flute (at least 2)", "dial_mm", list(readings_mm), source)
    for k, v in enumerate(readings_mm):
        _check(
            _finite(v) and abs(v) < 1.0,
            "must be a finite reading in mm (|r| < 1)",
            f"dial_mm[{k}]",
            v,
            source,
        )
    if n == 2:  # two flutes: only the difference is seen, and it lies along flute 0
        a, b = 0.5 * (readings_mm[0] - readings_mm[1]), 0.0
    else:
        # r_k = rho cos(lambda - k pitch) = a cos(k pitch) + b sin(k pitch), (a, b) = rho (cos, sin)(lambda)
        pitch = 2.0 * math.pi / n
        a = 2.0 / n * sum(v * math.cos(k * pitch) for k, v in enumerate(readings_mm))
        b = 2.0 / n * sum(v * math.sin(k * pitch) for k, v in enumerate(readings_mm))
    return math.hypot(a, b), math.degrees(math.atan2(b, a))


@dataclass(frozen=True)
class CutConditions:
    """One peripheral pass. Defaults: the thesis's experiment (§3.4): 1 mm radial, 35 mm axial,
    82 mm/min at 1000 rpm, climb milling."""

    radial_depth_mm: float = 1.0
    axial_depth_mm: float = 35.0
    feed_mm_min: float = 82.0
    spindle_rpm: float = 1000.0
    mode: MillingMode = "climb"

    def validate(self, tool: EndMill, source: str = "<input>") -> None:
        _check(
            _finite(self.radial_depth_mm) and 0 < self.radial_depth_mm <= tool.diameter_mm,
            "must be > 0 and at most the tool diameter",
            "radial_depth_mm",
            self.radial_depth_mm,
            source,
        )
        _check(
            _finite(self.axial_depth_mm) and self.axial_depth_mm > 0,
            "must be > 0",
            "axial_depth_mm",
            self.axial_depth_mm,
            source,
        )
        _check(
            _finite(self.feed_mm_min) and self.feed_mm_min > 0,
            "must be > 0",
            "feed_mm_min",
            self.feed_mm_min,
            source,
        )
        _check(
            _finite(self.spindle_rpm) and self.spindle_rpm > 0,
            "must be > 0",
            "spindle_rpm",
            self.spindle_rpm,
            source,
        )
        _check(self.mode in ("climb", "up"), "must be 'climb' or 'up'", "mode", self.mode, source)

    def feed_per_tooth_mm(self, tool: EndMill) -> float:
        """c = feed / (rpm * flutes).  The thesis cut: 82 / (1000 * 4) = 0.0205 mm (the thesis's
        text says 0.4 mm, which is not what its own feed and speed give)."""
        return self.feed_mm_min / (self.spindle_rpm * tool.flutes)


def kappa_rad(radial_depth_mm: float, diameter_mm: float) -> float:
    """Angular width of the cut, ``arccos(1 - 2 a_e / D)`` (rad); pi for a full slot."""
    return math.acos(max(-1.0, 1.0 - 2.0 * radial_depth_mm / diameter_mm))


def immersion_limits_rad(
    radial_depth_mm: float, diameter_mm: float, mode: MillingMode
) -> tuple[float, float]:
    """(phi_st, phi_ex) in rad for up or climb milling."""
    k = kappa_rad(radial_depth_mm, diameter_mm)
    return (0.0, k) if mode == "up" else (math.pi - k, math.pi)


@dataclass(frozen=True)
class Engagement:
    """Engagement geometry of one pass (angles in degrees, lengths in mm)."""

    phi_start_deg: float
    phi_exit_deg: float
    kappa_deg: float
    helix_lag_deg: float
    tooth_engagement_deg: float
    overlap_deg: float
    full_engagement_axial_mm: float
    contact_width_mm: float
    contact_arc_mm: float
    feed_per_tooth_mm: float


def engagement(tool: EndMill, cut: CutConditions) -> Engagement:
    """Angles and lengths the thesis quotes for its cut (§4.2, §4.3).

    * tooth engagement = kappa + helix lag over the axial depth (how long one flute is in the cut),
    * overlap = engagement - pitch (> 0: a flute enters before the previous one leaves),
    * full-engagement axial length = the height over which one flute's edge spans the whole kappa,
      ``kappa D / (2 tan beta)`` (the thesis's 8.79 mm; infinite for a straight flute),
    * contact width = the feed-direction extent of the arc, ``R sin(kappa)`` for a_e <= R,
    * contact arc = length of the helical edge in contact, from its width around and its height.
    """
    tool.validate()
    cut.validate(tool)
    k = kappa_rad(cut.radial_depth_mm, tool.diameter_mm)
    st, ex = immersion_limits_rad(cut.radial_depth_mm, tool.diameter_mm, cut.mode)
    tan_b = math.tan(math.radians(tool.helix_deg))
    lag = 2.0 * cut.axial_depth_mm * tan_b / tool.diameter_mm
    full_h = k * tool.diameter_mm / (2.0 * tan_b) if tan_b > 0 else math.inf
    width = tool.radius_mm * math.sin(k) if k <= math.pi / 2 else tool.radius_mm
    around = tool.radius_mm * k
    arc = math.hypot(around, full_h) if math.isfinite(full_h) else around
    return Engagement(
        phi_start_deg=math.degrees(st),
        phi_exit_deg=math.degrees(ex),
        kappa_deg=math.degrees(k),
        helix_lag_deg=math.degrees(lag),
        tooth_engagement_deg=math.degrees(k + lag),
        overlap_deg=math.degrees(k + lag - tool.pitch_rad),
        full_engagement_axial_mm=full_h,
        contact_width_mm=width,
        contact_arc_mm=arc,
        feed_per_tooth_mm=cut.feed_per_tooth_mm(tool),
    )
