"""Watching a dqtool run for what it must not do: read or write outside the case's folder.

Two detectors, neither needs strace:

- a ``sys.addaudithook`` hook on ``open`` events (every file Python code opens, numpy's and PyYAML's included);
  paths inside the case folder, the Python installation, the dqtool checkout and a few harmless system files are
  allowed, anything else is recorded;
- an inotify watch (Linux, through ctypes) on the case's ``outside/`` folder of bait files: it also sees the files
  usd-core's C++ opens, which no Python hook does.

In a subprocess the hook comes from ``fuzz/sitecustomize/sitecustomize.py`` (on ``PYTHONPATH``) and writes what it
saw to the file named by ``DQTOOL_FUZZ_OUTSIDE_LOG``; in-process, :func:`install_hook` and :func:`watching` do it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import struct
import sys
import sysconfig
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HARMLESS = (
    "/dev/null",
    "/dev/urandom",
    "/dev/shm/",
    "/etc/localtime",
    "/usr/share/zoneinfo/",
    "/etc/ld.so",
    "/proc/self/maps",
    "/sys/devices/system/cpu/",
    "/proc/cpuinfo",
    "/proc/meminfo",
    "/sys/fs/cgroup/",
    "/proc/self/cgroup",
    "/proc/self/mountinfo",
    "/proc/self/status",
    "/etc/mime.types",
    "/etc/os-release",
)


def _install_roots() -> tuple[str, ...]:
    paths = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix, str(REPO)}
    paths.update(p for p in sysconfig.get_paths().values())
    paths.update(p for p in sys.path if p and os.path.isdir(p) and p not in ("/", "/tmp"))
    return tuple(sorted({os.path.realpath(p).rstrip("/") + "/" for p in paths if p}))


class Recorder:
    """What the audit hook saw outside the allowed roots during the current trial."""

    def __init__(self):
        self.allowed: tuple[str, ...] = _install_roots()
        self.case_root: str | None = None
        self.extra: tuple[str, ...] = ()
        self.seen: list[str] = []

    def check(self, path) -> None:
        if self.case_root is None or not isinstance(path, (str, bytes, os.PathLike)):
            return
        text = os.fsdecode(path)
        full = os.path.realpath(text if os.path.isabs(text) else os.path.join(os.getcwd(), text))
        if full.startswith(self.case_root) or full.startswith(self.allowed) or full.startswith(self.extra):
            return
        if full.startswith(HARMLESS) or os.path.isdir(full):
            return
        self.seen.append(full)


RECORDER = Recorder()
_installed = False


def _hook(event: str, args) -> None:
    if event == "open" and args:
        RECORDER.check(args[0])


def install_hook() -> None:
    """Install the audit hook once per process (audit hooks cannot be removed; it is idle between trials)."""
    global _installed
    if not _installed:
        sys.addaudithook(_hook)
        _installed = True


class Inotify:
    """An inotify watch for opens and reads of the files in one folder (ctypes; Linux only, else a no-op)."""

    IN_ACCESS, IN_OPEN, IN_NONBLOCK = 0x1, 0x20, 0o4000

    def __init__(self, folder: Path):
        self.fd = -1
        name = ctypes.util.find_library("c")
        if not name or not sys.platform.startswith("linux"):
            return
        libc = ctypes.CDLL(name, use_errno=True)
        self.fd = libc.inotify_init1(self.IN_NONBLOCK)
        if self.fd >= 0 and libc.inotify_add_watch(self.fd, os.fsencode(folder), self.IN_OPEN | self.IN_ACCESS) < 0:
            os.close(self.fd)
            self.fd = -1

    def names(self) -> list[str]:
        """The names of the files opened or read since the last call (and closes the watch)."""
        if self.fd < 0:
            return []
        found = []
        try:
            while True:
                data = os.read(self.fd, 65536)
                offset = 0
                while offset + 16 <= len(data):
                    _, _, _, length = struct.unpack_from("iIII", data, offset)
                    name = data[offset + 16 : offset + 16 + length].rstrip(b"\0").decode(errors="replace")
                    found.append(name or ".")
                    offset += 16 + length
        except BlockingIOError:
            pass
        finally:
            os.close(self.fd)
            self.fd = -1
        return sorted(set(found))


@contextmanager
def watching(case_root: Path, outside: Path | None, extra: tuple[str, ...] = ()):
    """Record, during the ``with`` block, every open outside ``case_root`` (audit hook) and every open of a file in
    ``outside`` (inotify). Yields the list the findings are appended to (absolute paths)."""
    install_hook()
    found: list[str] = []
    watch = Inotify(outside) if outside is not None and outside.is_dir() else None
    RECORDER.case_root = os.path.realpath(case_root).rstrip("/") + "/"
    RECORDER.extra = tuple(os.path.realpath(p).rstrip("/") + "/" for p in extra)
    RECORDER.seen = []
    try:
        yield found
    finally:
        RECORDER.case_root = None
        found.extend(RECORDER.seen)
        if watch is not None:
            found.extend(str(outside / name) for name in watch.names())
