"""Where the daemon writes its recordings and from where ``load`` reads path files.

The systemd unit (systemd/rtctl.service) has no working directory of its own (it is ``/``) and a
read-only filesystem (``ProtectSystem=strict``) except its ``StateDirectory=`` and
``RuntimeDirectory=``; ``ProtectHome``/``PrivateTmp`` hide the operators' home and /tmp files.
So nothing may default to a path relative to the working directory there.  The data directory
is, in this order of precedence:

1. ``--data-dir DIR`` of ``rtctl run`` (must be absolute);
2. systemd's ``$STATE_DIRECTORY`` (the first of its ``:``-separated entries), ``/var/lib/rtctl``
   under the shipped unit;
3. for a daemon run by hand, the working directory, as before; but never ``/``, the working
   directory systemd gives a unit without ``WorkingDirectory=``: a daemon there with neither of
   the above is refused (``$INVOCATION_ID`` is no test of "under systemd": a desktop's terminals
   run as systemd user services and their shells inherit it).

An explicit config key beats all three: ``recorder.directory`` and ``api.path_dirs``, absolute as
given, relative ones under the data directory.  Left empty, recordings go to
``<data>/recordings`` and ``load`` reads from ``<data>/paths`` (created group-writable, mode
2770, so that operators in the daemon's group can put path files there), or, with the developer
default, from the working directory and the ``--path`` file's directory.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from rtctl.errors import ConfigError
from rtctl.pathread import allowed_dirs
from rtctl.runtime.config import Config

log = logging.getLogger(__name__)

PATHS_DIR_MODE = 0o2770  # operators (the daemon's group) write path files; setgid keeps the group


@dataclass(frozen=True)
class DataDirs:
    root: Path | None  # None: none found, working directory / (only absolute keys work)
    source: str  # what chose root: "--data-dir", "$STATE_DIRECTORY" or "working directory"
    recordings: Path | None  # None: the recorder is off
    paths: tuple[Path, ...]  # load's allowed directories, symlinks resolved
    paths_folder: Path | None  # <data>/paths when the defaults chose it (the daemon creates it)


def _root(data_dir: Path | None, environ: Mapping[str, str], cwd: Path) -> tuple[Path | None, str]:
    if data_dir is not None:
        if not data_dir.is_absolute():
            raise ConfigError(
                f"--data-dir: must be an absolute directory (got {str(data_dir)!r}); the service's"
                " working directory is /"
            )
        return data_dir, "--data-dir"
    state = [d for d in environ.get("STATE_DIRECTORY", "").split(":") if d]
    if state:
        return Path(state[0]), "$STATE_DIRECTORY"
    if cwd == Path("/"):  # a unit's default working directory, read-only under ProtectSystem=
        return None, "none"
    return cwd, "working directory"


def resolve(
    cfg: Config,
    data_dir: Path | None,
    environ: Mapping[str, str],
    cwd: Path,
    path_file: Path | None = None,
) -> DataDirs:
    """The daemon's directories by the precedence above; ConfigError when one cannot be placed.

    >>> from rtctl.runtime.config import Config
    >>> d = resolve(Config(), None, {"STATE_DIRECTORY": "/var/lib/rtctl"}, Path("/"))
    >>> d.recordings, d.paths_folder
    (PosixPath('/var/lib/rtctl/recordings'), PosixPath('/var/lib/rtctl/paths'))
    >>> resolve(Config(), None, {}, Path("/home/me/cut")).recordings
    PosixPath('/home/me/cut/recordings')
    """
    root, source = _root(data_dir, environ, cwd)

    def under_root(key: str, value: str) -> Path:
        if os.path.isabs(value):
            return Path(value)
        if root is None:
            raise ConfigError(
                f"{key}: {value!r} is relative, and the daemon has neither --data-dir nor"
                " $STATE_DIRECTORY and runs from /; give an absolute directory, --data-dir, or"
                " StateDirectory=rtctl in its unit"
            )
        return root / value

    recordings = (
        under_root("recorder.directory", cfg.recorder.directory or "recordings")
        if cfg.recorder.enabled
        else None
    )
    folder: Path | None = None
    if cfg.api.path_dirs:
        dirs = [str(under_root("api.path_dirs", d)) for d in cfg.api.path_dirs]
    elif source == "working directory":
        dirs = []  # allowed_dirs' own default: the working directory and the --path file's
    else:
        folder = under_root("api.path_dirs", "paths")
        dirs = [str(folder)]
    return DataDirs(root, source, recordings, allowed_dirs(dirs, {}, cwd, path_file), folder)


def make_paths_folder(folder: Path) -> None:
    """Create ``<data>/paths`` group-writable if missing; an existing one is left as it is."""
    if folder.is_dir():
        return
    try:
        folder.mkdir(parents=True)
        os.chmod(folder, PATHS_DIR_MODE)  # not from mkdir's mode: the unit's UMask=0027 masks it
    except OSError as exc:
        # Not fatal: load then says the file is not there; the log says why once.
        log.warning("cannot create the path folder %s (%s); load will find nothing there", folder, exc)
