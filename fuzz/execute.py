"""Running dqtool on one case, guarded: a timeout against hangs, an address-space limit against memory blow-ups,
the read watch of :mod:`fuzz.guard`, and a before/after fingerprint of the inputs.

Two ways, same facts (:class:`fuzz.outcome.Run`):

- :func:`run_subprocess`: ``python -m dqtool ...`` in a child with ``RLIMIT_AS`` and a wall-clock timeout (what the
  corpus tests and every reproduction use);
- :class:`Workers`: long-lived worker processes (one per core) that run the CLI in-process, about 20 times faster:
  stdout and stderr captured at the file-descriptor level (usd-core's C++ diagnostics included), ``SIGALRM`` for
  hangs in Python code, the parent's timeout and a respawn for hangs in C code and for kills.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from .guard import REPO, watching
from .outcome import Run

MEMORY_LIMIT = 4 << 30  # bytes of address space a run may map; a small file must never need more
SITECUSTOMIZE = Path(__file__).resolve().parent / "sitecustomize"


@dataclass
class Trial:
    """One dqtool command on one case folder (``asset/`` inputs, ``outside/`` bait, ``out/`` outputs)."""

    name: str
    root: str
    argv: list[str]
    several_lines_ok: bool = False
    env: dict[str, str] = field(default_factory=dict)

    @property
    def asset(self) -> Path:
        return Path(self.root) / "asset"

    @property
    def outside(self) -> Path:
        return Path(self.root) / "outside"

    @property
    def out(self) -> Path:
        return Path(self.root) / "out"

    def command_line(self) -> str:
        """The shell line that reproduces the run from the case folder."""
        import shlex

        return "python -m dqtool " + " ".join(shlex.quote(a.replace(self.root, ".")) for a in self.argv)


def fingerprint(folder: Path) -> dict[str, str]:
    """Name -> a fingerprint of every regular file under ``folder`` (FIFOs, devices and links out are not opened):
    size, modification time and, up to 64 MiB, the sha256 of the content (sparse 64 GiB bait is not read)."""
    prints = {}
    for path in sorted(folder.rglob("*")) if folder.is_dir() else []:
        if path.is_symlink() or not path.is_file():
            continue
        info = path.stat()
        digest = hashlib.sha256()
        if info.st_size <= 64 << 20:
            digest.update(path.read_bytes())
        prints[str(path.relative_to(folder))] = f"{info.st_size}/{info.st_mtime_ns}/{digest.hexdigest()}"
    return prints


def _changed(before: dict[str, str], after: dict[str, str]) -> list[str]:
    return sorted(name for name in before.keys() | after.keys() if before.get(name) != after.get(name))


def _outputs(trial: Trial) -> list[str]:
    return sorted(p.name for p in trial.out.iterdir()) if trial.out.is_dir() else []


def _limit_memory(limit: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def run_subprocess(trial: Trial, timeout: float = 60.0, memory: int = MEMORY_LIMIT) -> Run:
    """Run ``python -m dqtool ARGV`` in a child process, watched; see the module docstring."""
    log = Path(tempfile.mkstemp(prefix="dqtool-fuzz-reads-", suffix=".txt")[1])
    scratch = Path(trial.root) / ".tmp"  # the child's TMPDIR: tempfile's probe file then stays inside the case
    scratch.mkdir(exist_ok=True)
    env = dict(
        os.environ,
        TMPDIR=str(scratch),
        PYTHONPATH=str(SITECUSTOMIZE),
        DQTOOL_FUZZ_REPO=str(REPO),
        DQTOOL_FUZZ_ROOT=trial.root,
        DQTOOL_FUZZ_OUTSIDE_LOG=str(log),
        DQTOOL_FUZZ_ALLOW=os.pathsep.join(_cache_dirs()),
        PYTHONWARNINGS="default",
        COLUMNS="200",
        **trial.env,
    )
    before = fingerprint(trial.asset)
    started = time.perf_counter()
    timed_out = False
    with watching(Path(trial.root), trial.outside) as outside_inotify:
        child = subprocess.Popen(
            [sys.executable, "-m", "dqtool", *trial.argv],
            cwd=trial.root,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            preexec_fn=lambda: _limit_memory(memory),
            start_new_session=True,
        )
        try:
            stdout, stderr = child.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
            os.killpg(child.pid, signal.SIGKILL)
            stdout, stderr = child.communicate()
    seconds = time.perf_counter() - started
    outside = [line for line in log.read_text().splitlines() if line] + [
        p for p in outside_inotify if not p.startswith(trial.root + "/asset")
    ]
    log.unlink()
    code = child.returncode
    return Run(
        code=code,
        stdout=stdout.decode(errors="replace"),
        stderr=stderr.decode(errors="replace"),
        seconds=seconds,
        timed_out=timed_out,
        outside=sorted(set(outside)),
        outputs_on_refusal=_outputs(trial) if code == 2 else [],
        inputs_changed=_changed(before, fingerprint(trial.asset)),
    )


def _cache_dirs() -> list[str]:
    """Folders dqtool may legitimately write to outside the case: the plugin cache, the numba cache."""
    folders = [os.environ.get("DQTOOL_CACHE_DIR", ""), os.environ.get("NUMBA_CACHE_DIR", "")]
    return [f for f in folders if f]


# ------------------------------------------------------------------------------------------------ in-process


class TrialTimeout(BaseException):
    """Raised by SIGALRM in a worker; a BaseException so dqtool's catch-all for unforeseen errors does not eat it."""


def _alarm(signum, frame):
    raise TrialTimeout()


def run_in_process(trial: Trial, timeout: float) -> Run:
    """Run the CLI in this process (a worker), with stdout and stderr captured at the descriptor level."""
    from dqtool.cli.main import cli

    before = fingerprint(trial.asset)
    captured = {fd: tempfile.TemporaryFile() for fd in (1, 2)}
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    code, timed_out = 0, False
    cwd = os.getcwd()
    started = time.perf_counter()
    with watching(Path(trial.root), trial.outside, tuple(_cache_dirs())) as outside:
        sys.stdout.flush(), sys.stderr.flush()
        for fd, handle in captured.items():
            os.dup2(handle.fileno(), fd)
        old_handler = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout)
        try:
            os.chdir(trial.root)
            cli.main(list(trial.argv), prog_name="dqtool")
        except SystemExit as done:
            code = done.code if isinstance(done.code, int) else (0 if done.code is None else 2)
        except TrialTimeout:
            timed_out = True
        except BaseException as error:  # noqa: BLE001 - escaped dqtool's own handlers: report as a traceback
            import traceback

            sys.stderr.write(
                "Traceback (most recent call last): escaped the CLI\n" + "".join(traceback.format_exception(error))
            )
            code = 2
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old_handler)
            os.chdir(cwd)
            sys.stdout.flush(), sys.stderr.flush()
            for fd in (1, 2):
                os.dup2(saved[fd], fd)
                os.close(saved[fd])
    seconds = time.perf_counter() - started
    text = {}
    for fd, handle in captured.items():
        handle.seek(0)
        text[fd] = handle.read().decode(errors="replace")
        handle.close()
    outside = [p for p in outside if not p.startswith(str(trial.asset))]
    return Run(
        code=code,
        stdout=text[1],
        stderr=text[2],
        seconds=seconds,
        timed_out=timed_out,
        outside=sorted(set(outside)),
        outputs_on_refusal=_outputs(trial) if code == 2 else [],
        inputs_changed=_changed(before, fingerprint(trial.asset)),
    )


def _worker_main(connection, memory: int) -> None:
    _limit_memory(memory)
    os.environ.setdefault("COLUMNS", "200")
    import warnings

    warnings.simplefilter("default")  # as a fresh process shows them: a raw warning is a finding

    while True:
        try:
            message = connection.recv()
        except EOFError:
            return
        if message is None:
            return
        trial, timeout = message
        connection.send(run_in_process(trial, timeout))


class Workers:
    """A pool of in-process workers; a worker that hangs in C code or dies is replaced, its trial counted as such.

    Use as a context manager; :meth:`run` is called from one thread per worker slot.
    """

    def __init__(self, count: int = 2, memory: int = MEMORY_LIMIT, recycle_after: int = 150):
        self.context = multiprocessing.get_context("spawn")
        self.memory = memory
        self.recycle_after = recycle_after
        self.slots: list[list] = [[None, None, 0] for _ in range(count)]  # process, connection, trials run

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for slot in self.slots:
            self._stop(slot)

    def _start(self, slot: list) -> None:
        parent, child = self.context.Pipe()
        process = self.context.Process(target=_worker_main, args=(child, self.memory), daemon=True)
        process.start()
        child.close()
        slot[:] = [process, parent, 0]

    def _stop(self, slot: list, kill: bool = False) -> None:
        process, connection, _ = slot
        if process is None:
            return
        if not kill:
            try:
                connection.send(None)
            except (BrokenPipeError, OSError):
                pass
            process.join(5)
        if process.is_alive():
            process.kill()  # this worker's own pid, started above
            process.join()
        connection.close()
        slot[:] = [None, None, 0]

    def run(self, index: int, trial: Trial, timeout: float) -> Run:
        """Run ``trial`` on worker slot ``index``."""
        slot = self.slots[index]
        if slot[0] is None or slot[2] >= self.recycle_after:
            self._stop(slot)
            self._start(slot)
        process, connection, _ = slot
        slot[2] += 1
        started = time.perf_counter()
        connection.send((trial, timeout))
        if connection.poll(timeout + 15):
            try:
                return connection.recv()
            except EOFError:  # it died (a signal): the pipe closes before the process is reaped
                process.join(5)
        hung = process.is_alive()
        self._stop(slot, kill=True)  # reaps it: exitcode is known after this
        died = process.exitcode if process.exitcode is not None and process.exitcode < 0 else -9
        return Run(
            code=0 if hung else died,
            stdout="",
            stderr="",
            seconds=time.perf_counter() - started,
            timed_out=hung,
            outputs_on_refusal=_outputs(trial),
            inputs_changed=[],
        )
