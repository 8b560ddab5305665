"""Step response of the shipped PID form, for docs/control.md (run: python docs/control_step.py).

The model is the one the design note uses: the robot accumulates every increment the daemon
sends (RSI ``#RELATIVE``), and the tracker sees the result ``delay`` cycles later (IPO pipeline
+ tracker + transport).  A 1 mm static error appears at t = 0 — the kinematic error the tracker
sees and the robot does not.  ``positional`` shows the other choice the design note warns
about: the same gains, the PID output sent as the *total* correction (``#ABSOLUTE``).

Prints the figures quoted in docs/control.md and, with ``--png``, writes docs/control-step.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rtctl.runtime.config import ControlConfig, LimitsConfig
from rtctl.runtime.pid import AxisPid

DT_S = 0.004
TOL_MM = 0.01


def pid() -> AxisPid:
    c, lim = ControlConfig(), LimitsConfig()
    return AxisPid(c.kp, c.ki, c.kd, DT_S, lim.step_mm, c.integral_limit_mm_s)


def velocity_form(cycles: int, delay: int = 3, step_mm: float = 1.0) -> list[float]:
    """Tool position (mm) per cycle: increments accumulated by the robot, measured late."""
    ctl = pid()
    pos = [0.0] * (delay + 1)
    for _ in range(cycles):
        pos.append(pos[-1] + ctl.step(step_mm - pos[-1 - delay]))
    return pos[delay + 1 :]


def positional_form(cycles: int, delay: int = 3, step_mm: float = 1.0) -> list[float]:
    """Same gains, output taken as the total correction (no per-cycle clamp: it is a total)."""
    c = ControlConfig()
    integral, pos = 0.0, [0.0] * (delay + 1)
    for _ in range(cycles):
        e = step_mm - pos[-1 - delay]
        integral = max(-c.integral_limit_mm_s * 100, min(c.integral_limit_mm_s * 100, integral + e * DT_S))
        pos.append(c.kp * e + c.ki * integral)
    return pos[delay + 1 :]


def settle_s(pos: list[float], target: float = 1.0, tol: float = TOL_MM) -> float:
    """First time after which |target − pos| stays below ``tol``."""
    k = len(pos)
    while k > 0 and abs(target - pos[k - 1]) < tol:
        k -= 1
    return k * DT_S if k < len(pos) else float("inf")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--png", action="store_true", help="write docs/control-step.png (matplotlib)")
    args = p.parse_args()
    v = velocity_form(2500)
    print(
        f"velocity form, 3 cycles delay: settle to {TOL_MM} mm in {settle_s(v):.3f} s, "
        f"overshoot {100 * (max(v) - 1):.1f} % (peak {max(v):.4f} mm at {v.index(max(v)) * DT_S:.3f} s), "
        f"2 % band in {settle_s(v, tol=0.02):.3f} s"
    )
    for d in (0, 1, 3, 5, 10):
        w = velocity_form(2500, delay=d)
        print(f"  delay {d:2d} cycles: settle {settle_s(w):.3f} s, overshoot {100 * (max(w) - 1):5.1f} %")
    print("  t [s]   position [mm]")
    for t in (0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.5, 2.0):
        print(f"  {t:5.2f}   {v[round(t / DT_S)]:.4f}")
    a = positional_form(20000)
    print(
        f"positional form (same gains as a total): settle to {TOL_MM} mm in {settle_s(a):.1f} s, "
        f"first-cycle output {a[0]:.4f} mm"
    )
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
        t = [k * DT_S for k in range(len(v))]
        ax.plot(t, v, label="velocity form (shipped), 3 cycles delay")
        ax.plot(t, a[: len(v)], "--", label="positional form (same gains), for comparison")
        ax.axhspan(1 - TOL_MM, 1 + TOL_MM, color="0.85", label=f"±{TOL_MM} mm")
        ax.set_xlim(0, 3)
        ax.set_xlabel("time [s]  (4 ms cycles)")
        ax.set_ylabel("tool position [mm]")
        ax.set_title("1 mm step, Kp 0.05 /cycle, Ki 0.3 1/(s·cycle), Kd 0")
        ax.legend(loc="lower right", fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(Path(__file__).with_name("control-step.png"))


if __name__ == "__main__":
    main()
