"""The robot program of a local calibration: rtctl_local.src/.dat, written from a pose plan.

It is the kit's capture program (krl/rtctl_capture.src) over an array of poses: PTP to each, RSI on
while the daemon takes the pair, the daemon's Stop ends RSI_MOVECORR(), RSI off, the next pose.
The frames and numbers are the kit's (RTCTL_BASE_NO, RTCTL_TOOL_NO in the .dat: the same as the
cutting program's), and the context is rtctl_relative.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rtctl.pathio.krlwrite import INI_FOLD

# The kit's start pose's configuration (krl/rtctl_relative.dat): every pose of a plan is solved
# continuously from it, so it keeps that configuration; T follows each pose's own joint signs.
STATUS_S = 2

_SRC = """&ACCESS RVP
&REL 1
&PARAM TEMPLATE = C:\\KRC\\Roboter\\Template\\vorgabe
&PARAM EDITMASK = *
DEF rtctl_local( )
; ---------------------------------------------------------------------------------------------
; rtctl local calibration: the robot stands still at each of the {n} poses of the plan
; (rtctl calibrate local plan) while the sensor PC records one pair at each:
;   rtctl calibrate local capture --plan plan.json --out pairs.csv
; takes them all in order; the daemon's <Stop>1</Stop> after each ends RSI_MOVECORR() and the
; program moves on.  Written by rtctl; the context and numbers are the kit's (krl/README.md).
; ---------------------------------------------------------------------------------------------
DECL INT ret     ; what each RSI function returns: RSIOK, or the reason it failed
DECL INT contid  ; the context's id, from RSI_CREATE
DECL INT i       ; the pose

{ini}

; The frames the cut runs in: the model holds only for these.
$BASE = BASE_DATA[RTCTL_BASE_NO]
$TOOL = TOOL_DATA[RTCTL_TOOL_NO]
$LOAD = LOAD_DATA[RTCTL_TOOL_NO]

BAS (#VEL_PTP, 20 )
PTP XHOME

ret = RSI_CREATE("rtctl_relative", contid, TRUE)
IF (ret <> RSIOK) THEN
  HALT  ; the context or its ETHERNET config is missing or does not load (krl/README.md)
ENDIF

FOR i = 1 TO RTCTL_LOCAL_N
  PTP XLOC[i]
  WAIT SEC 0  ; stop the advance run: RSI_ON finds the robot standing on the pose
  ret = RSI_ON(#RELATIVE, #IPO_FAST)
  IF (ret <> RSIOK) THEN
    HALT  ; nobody answered: start rtctl first (docs/commissioning.md)
  ENDIF
  RSI_MOVECORR()  ; returns on the daemon's Stop = 1, once the pair is recorded
  ret = RSI_OFF()
  IF (ret <> RSIOK) THEN
    HALT
  ENDIF
ENDFOR

ret = RSI_DELETE(contid)
IF (ret <> RSIOK) THEN
  HALT
ENDIF
PTP XHOME
END
"""

_DAT_HEAD = """&ACCESS RVP
&REL 1
DEFDAT rtctl_local
;FOLD EXTERNAL DECLARATIONS;%{{PE}}%MKUKATPBASIS,%CEXT,%VCOMMON,%P
;FOLD BASISTECH EXT;%{{PE}}%MKUKATPBASIS,%CEXT,%VEXT,%P
EXT  BAS (BAS_COMMAND  :IN,REAL  :IN )
DECL INT SUCCESS
;ENDFOLD (BASISTECH EXT)
;FOLD USER EXT;%{{E}}%MKUKATPUSER,%CEXT,%VEXT,%P
;Make your modifications here

;ENDFOLD (USER EXT)
;ENDFOLD (EXTERNAL DECLARATIONS)

; The kit's numbers (the cutting program's .dat): the frames the plan's poses are in.
DECL INT RTCTL_BASE_NO=1
DECL INT RTCTL_TOOL_NO=1
DECL E6AXIS XHOME={{A1 0.0,A2 -90.0,A3 90.0,A4 0.0,A5 0.0,A6 0.0,E1 0.0,E2 0.0,E3 0.0,E4 0.0,E5 0.0,E6 0.0}}

; The plan's poses (mm, deg in BASE_DATA[RTCTL_BASE_NO], TCP TOOL_DATA[RTCTL_TOOL_NO]), in order.
DECL INT RTCTL_LOCAL_N={n}
DECL E6POS XLOC[{n}]
"""


def turn(q_deg: NDArray[np.float64]) -> int:
    """KUKA's Turn: bit k set when joint A(k+1) is negative."""
    return sum(1 << k for k in range(6) if q_deg[k] < 0.0)


def write_local_program(
    folder: Path, poses_mm_deg: NDArray[np.float64], q_deg: NDArray[np.float64]
) -> list[Path]:
    """Write rtctl_local.src and .dat into ``folder``; the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    n = len(poses_mm_deg)
    lines = [_DAT_HEAD.format(n=n)]
    for k, (p, q) in enumerate(zip(poses_mm_deg, q_deg, strict=True), start=1):
        x, y, z, a, b, c = (float(v) for v in p)
        lines.append(
            f"XLOC[{k}]={{X {x:.3f},Y {y:.3f},Z {z:.3f},A {a:.4f},B {b:.4f},C {c:.4f},"
            f"S {STATUS_S},T {turn(q)},E1 0.0,E2 0.0,E3 0.0,E4 0.0,E5 0.0,E6 0.0}}\n"
        )
    lines.append("ENDDAT\n")
    src, dat = folder / "rtctl_local.src", folder / "rtctl_local.dat"
    src.write_text(_SRC.format(n=n, ini=INI_FOLD), encoding="utf-8")
    dat.write_text("".join(lines), encoding="utf-8")
    return [src, dat]


_XLOC = re.compile(r"XLOC\[(\d+)\]=\{X ([-\d.]+),Y ([-\d.]+),Z ([-\d.]+),A ([-\d.]+),B ([-\d.]+),C ([-\d.]+)")


def read_local_poses(dat: Path) -> list[tuple[float, ...]]:
    """XLOC[1..n] of a written rtctl_local.dat, in order, as X, Y, Z, A, B, C (mm, deg): the poses
    the robot runs (to the .dat's precision)."""
    found = sorted(_XLOC.findall(dat.read_text(encoding="utf-8")), key=lambda m: int(m[0]))
    return [tuple(float(v) for v in m[1:]) for m in found]
