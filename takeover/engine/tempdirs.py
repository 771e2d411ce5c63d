"""The project's folders in the temp directory, named with the PID of the process that owns them.

A process removes its own folders on exit, error, Ctrl-C and SIGTERM (docs/reliability.md,
section 8, item 3); SIGKILL runs no code, so a killed process leaves them. The first folder a
process makes removes, before, the folders of processes that are gone:

    takeover-<kind>.pid<PID>-<8 characters of tempfile>

is removed when no process <PID> exists, the folder belongs to this user and is a folder (not a
symbolic link). A folder whose PID a live process has since been given stays (it is removed
once that process is gone too); nothing else in the temp directory is touched.
"""
from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
from pathlib import Path

PREFIX = "takeover-"
#: a folder made by :func:`make` (tempfile's random part: 8 of ``[a-z0-9_]``)
_NAME = re.compile(r"^takeover-.*\.pid([0-9]+)-[a-z0-9_]{8}$")
_swept = False


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (of any user)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OverflowError:
        return False
    return True


def stale(root: Path | str | None = None) -> list[Path]:
    """This user's folders in ``root`` (the temp directory) whose process is gone."""
    root = Path(root or tempfile.gettempdir())
    out = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return out
    for entry in entries:
        m = _NAME.match(entry.name)
        if m is None or int(m.group(1)) == os.getpid():
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not pid_alive(int(m.group(1))):
            out.append(Path(entry.path))
    return out


def sweep(root: Path | str | None = None) -> list[Path]:
    """Remove the stale folders of :func:`stale`; the ones removed."""
    removed = []
    for folder in stale(root):
        shutil.rmtree(folder, ignore_errors=True)
        if not folder.exists():
            removed.append(folder)
    return removed


def make(kind: str) -> Path:
    """A new folder ``takeover-<kind>.pid<PID>-XXXXXXXX`` in the temp directory; the first
    call of a process removes the stale folders of dead processes first."""
    global _swept
    if not _swept:
        _swept = True
        sweep()
    return Path(tempfile.mkdtemp(prefix=f"{PREFIX}{kind}.pid{os.getpid()}-"))
