"""The robot model the ``[robot]`` section describes, checked key by key.

One function builds it for the whole runtime (the joint corrections, the path checks) and for the
config loader, which builds it once to refuse a bad URDF before anything starts.  Pinocchio is
imported only here and only when a model is wanted: ``rtctl status`` does not pay for it.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import TYPE_CHECKING

from rtctl.errors import ConfigError, RobotModelError

if TYPE_CHECKING:
    from rtctl.robot.model import RobotModel
    from rtctl.runtime.config import RobotConfig

# Joint limits are compared in degrees; a URDF's radians rounded to 4 decimals (±185° written as
# ±3.2289) are 0.003° off, and a cell config that repeats the datasheet's ±185 must still load.
_LIMIT_SLACK_DEG = 0.01
_MAX_URDF_BYTES = 16 * 1024 * 1024


def resolve_urdf(cfg: RobotConfig, config_file: Path) -> str:
    """``robot.urdf`` as an absolute path: a relative one is taken from the config file's directory."""
    if not cfg.urdf or Path(cfg.urdf).is_absolute():
        return cfg.urdf
    return str((config_file.parent / cfg.urdf).absolute())


def robot_model(cfg: RobotConfig, *, where: str = "config") -> RobotModel | None:
    """The model ``cfg`` describes (None for ``model = "none"``); ConfigError naming the key and value."""
    if cfg.model == "none":
        return None
    from rtctl.robot.model import DEG, KR500_JOINT_STIFFNESS_NM_PER_RAD, RobotModel
    from rtctl.robot.urdf import UrdfError, load_chain, shipped_kr500_urdf

    def fail(key: str, msg: str, value: object) -> ConfigError:
        return ConfigError(f"{where}: robot.{key}: {msg} (got {value!r})")

    if cfg.model == "kr500":
        xml = shipped_kr500_urdf()
    else:
        file = Path(cfg.urdf)
        try:
            # A device or a FIFO would never end; a kinematic URDF is kilobytes (meshes are apart).
            st = file.stat()
            if not stat.S_ISREG(st.st_mode) or st.st_size > _MAX_URDF_BYTES:
                raise fail("urdf", f"not a regular file of at most {_MAX_URDF_BYTES} bytes: {file}", cfg.urdf)
            xml = file.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise fail("urdf", f"cannot read the URDF file {file}: {exc}", cfg.urdf) from exc
    try:
        pin_model, tip = load_chain(xml, base_link=cfg.base_link, tip_link=cfg.tip_link)
    except UrdfError as exc:
        value = {"urdf": cfg.urdf or "<the shipped kr500.urdf>", "base_link": cfg.base_link}.get(
            exc.key, cfg.tip_link
        )
        raise fail(exc.key, str(exc), value) from exc
    names = [pin_model.names[j] for j in range(1, 7)]
    lo_urdf = [float(v) / DEG for v in pin_model.lowerPositionLimit]
    hi_urdf = [float(v) / DEG for v in pin_model.upperPositionLimit]
    for i, (lo, hi) in enumerate(cfg.joint_limits_deg):
        if lo < lo_urdf[i] - _LIMIT_SLACK_DEG or hi > hi_urdf[i] + _LIMIT_SLACK_DEG:
            # Narrowing limits for a cell is normal; widening them would let a path check pass a
            # pose the robot's own software limits refuse.
            raise fail(
                f"joint_limits_deg[{i}]",
                f"A{i + 1} (URDF joint '{names[i]}') must stay inside the URDF's limits "
                f"[{lo_urdf[i]:.3f}, {hi_urdf[i]:.3f}] deg",
                [lo, hi],
            )
    if cfg.joint_stiffness_nm_per_rad:
        stiffness: tuple[float, ...] | None = cfg.joint_stiffness_nm_per_rad
    else:
        stiffness = KR500_JOINT_STIFFNESS_NM_PER_RAD if cfg.model == "kr500" else None
    try:
        return RobotModel(
            tool_pose=cfg.tool_pose,
            joint_stiffness_Nm_per_rad=stiffness,
            pin_model=pin_model,
            flange_frame=tip,
            joint_limits_deg=cfg.joint_limits_deg or None,
        )
    except RobotModelError as exc:  # checked above key by key; this is the backstop
        raise fail("urdf", str(exc), cfg.urdf or "<the shipped kr500.urdf>") from exc
