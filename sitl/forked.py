"""Fork start: children forked from a warm launcher instead of spawned (issue 15, start-up).

A spawned child (:func:`sitl.processes.spawn`) starts a fresh interpreter and imports numpy,
the bindings, the models and the autopilot again: about 0.2 s of CPU each, on two cores
shared with the launcher.  :func:`fork_child` forks the launcher once it has imported what
the children share (:data:`COMMON_MODULES`; :meth:`sitl.stack.Stack.fork` forks the
autopilot, which imports its own modules while the launcher imports numpy, then the
simulator), and the child runs the same entry point as
``python -m sitl serve ...`` / ``python -m autopilot ...`` (``runpy`` of the package's
``__main__``, with that ``sys.argv``), so it prints the same lines, handles SIGTERM the
same way (its own fresh event loop) and exits with the same codes.  Like a spawned child it
has ``/dev/null`` as stdin, its stdout and stderr on pipes (stdout block-buffered, as on a
pipe), ``PR_SET_PDEATHSIG`` = SIGTERM, and its command line (``/proc/PID/cmdline``, what
``ps`` and ``pgrep -f`` read) is the one a spawned child would have, space-separated in
the launcher's argument and environment area, as ``setproctitle`` does.

Only from a single-threaded process with no event loop yet (:func:`can_fork`): ``gcs fly``
forks before it runs its loop.  ``BA_FORK_START=0`` turns it off (then, and everywhere else,
children are spawned).  numpy's BLAS is limited to one thread first (:func:`prepare`): its
pool's threads are not carried over by fork, and the stack's matrices are 3x3 and 4x4.

:class:`ForkedProcess` gives the launcher what :class:`asyncio.subprocess.Process` gives
:class:`sitl.processes.Child`: ``pid``, ``returncode``, ``stdout`` and ``stderr`` stream
readers, ``wait``, ``send_signal``, ``kill``; it is waited for through a pidfd, with no
SIGCHLD handler.
"""

from __future__ import annotations

import asyncio
import atexit
import contextlib
import ctypes
import gc
import importlib
import io
import os
import runpy
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence

ENV = "BA_FORK_START"
"""``BA_FORK_START=0`` in the environment: children are always spawned (exec)."""
COMMON_MODULES = ("asyncio", "mavlink_dialect.mavlink", "mavlink_dialect.links",
                  "mavlink_dialect.udp_link",
                  "mavlink_dialect.fastcodec", "mavlink_dialect.event_loop",
                  "mavlink_dialect.signing", "mavlink_dialect.shm_link", "airframe.vehicle")
"""What the simulator, the autopilot and the ground station all import (the bindings, the
links), loaded once in the launcher before the first fork."""
OPTIONAL_MODULES = ("uvloop",)
"""Imported with :data:`COMMON_MODULES` where installed (the event loop every process runs
on; importing it makes no loop and no thread)."""
SIMULATOR_SHARED = ("numpy",)
"""What the simulator shares with the ground station's summary, loaded before its fork
(the autopilot, forked first, needs none of it)."""
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
PR_SET_PDEATHSIG = 1
ABANDON_TIMEOUT_S = 2.0
"""How long :meth:`ForkedProcess.abandon` waits for a SIGTERM'd child before SIGKILL."""
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
"""Held (blocked) in the launcher from before its first fork until its event loop handles
them (:func:`held_stop_signals`); a child unblocks them at once."""
_STAT_ARG_START = 45
"""Index of ``arg_start`` in ``/proc/self/stat`` after the command name (field 48)."""


def enabled() -> bool:
    """Whether fork start is on (Linux with pidfds, not ``BA_FORK_START=0``)."""
    return (os.environ.get(ENV, "1") != "0" and sys.platform.startswith("linux")
            and hasattr(os, "pidfd_open") and hasattr(os, "fork"))


def single_threaded() -> bool:
    """Whether this process runs one thread (native ones counted: a BLAS pool...)."""
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return threading.active_count() == 1


def can_fork() -> bool:
    """:func:`enabled`, and this process has one thread and no running event loop."""
    if not enabled() or threading.active_count() != 1 or not single_threaded():
        return False
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return True
    return False


def prepare(modules: Sequence[str]) -> None:
    """Import ``modules`` (numpy's BLAS set to one thread first), then freeze them out of gc.

    Frozen objects are never touched by the children's collections: their pages stay
    shared with the launcher (copy on write).  A BLAS thread pool would not be carried
    over to a child: one thread (the environment variables are the children's too).
    """
    if "numpy" not in sys.modules:
        for name in BLAS_THREADS:
            os.environ[name] = "1"
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for name in modules:
            if name in OPTIONAL_MODULES:
                with contextlib.suppress(ImportError):
                    importlib.import_module(name)
            else:
                importlib.import_module(name)
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()


class ForkedProcess:
    """A forked child as :class:`sitl.processes.Child` uses a process (see the module)."""

    def __init__(self, pid: int, stdout_fd: int, stderr_fd: int) -> None:
        self.pid = pid
        self._fds = {"stdout": stdout_fd, "stderr": stderr_fd}
        self._pidfd: int | None = os.pidfd_open(pid)
        self._returncode: int | None = None
        self.stdout: asyncio.StreamReader | None = None
        self.stderr: asyncio.StreamReader | None = None

    async def attach(self) -> None:
        """Read its pipes through this event loop (``stdout``, ``stderr``)."""
        loop = asyncio.get_running_loop()
        for name, fd in self._fds.items():
            reader = asyncio.StreamReader(limit=2**16)
            await loop.connect_read_pipe(lambda r=reader: asyncio.StreamReaderProtocol(r),
                                         os.fdopen(fd, "rb", buffering=0))
            setattr(self, name, reader)
        self._fds = {}

    @property
    def returncode(self) -> int | None:
        """The exit code once it exited (``-N``: killed by signal N), else None."""
        if self._returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its code is lost
                pid, status = self.pid, 255 << 8
            if pid:
                self._returncode = os.waitstatus_to_exitcode(status)
                self._close_pidfd()
        return self._returncode

    def _close_pidfd(self) -> None:
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None

    async def wait(self) -> int:
        """Wait for it to exit; its exit code."""
        while self.returncode is None:
            assert self._pidfd is not None
            loop = asyncio.get_running_loop()
            exited = loop.create_future()
            pidfd = self._pidfd
            loop.add_reader(pidfd, _resolve, exited)
            try:
                await exited
            finally:
                loop.remove_reader(pidfd)
        assert self._returncode is not None
        return self._returncode

    @property
    def own_fds(self) -> tuple[int, ...]:
        """Its unattached pipes' read ends and its pidfd (a child forked later closes them)."""
        pidfd = () if self._pidfd is None else (self._pidfd,)
        return (*self._fds.values(), *pidfd)

    def send_signal(self, signum: int) -> None:
        """Send ``signum`` unless it was reaped (ProcessLookupError if it is gone)."""
        if self.returncode is None:
            os.kill(self.pid, signum)

    def kill(self) -> None:
        """SIGKILL."""
        self.send_signal(signal.SIGKILL)

    def close(self) -> None:
        """Close the pipes not attached (a start given up before the event loop)."""
        for fd in self._fds.values():
            with contextlib.suppress(OSError):
                os.close(fd)
        self._fds = {}

    def abandon(self, timeout_s: float = ABANDON_TIMEOUT_S) -> None:
        """A start given up outside an event loop: SIGTERM, then reaped, pipes and pidfd closed.

        SIGKILL after ``timeout_s``; blocks for at most that long.
        """
        with contextlib.suppress(ProcessLookupError):
            self.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        while self.returncode is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if self.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                self.kill()
            with contextlib.suppress(ChildProcessError):
                _, status = os.waitpid(self.pid, 0)
                self._returncode = os.waitstatus_to_exitcode(status)
        self._close_pidfd()
        self.close()


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)


def fork_child(args: Sequence[str], *, close_in_child: Sequence[int] = ()) -> ForkedProcess:
    """Fork a child that runs ``python ARGS`` (``["-m", PACKAGE, ...]``) in this interpreter.

    ``close_in_child``: descriptors the child must not keep (a port the launcher holds,
    the other children's pipes).  Raises ValueError for anything but ``-m PACKAGE``.
    """
    if len(args) < 2 or args[0] != "-m":
        raise ValueError(f"fork start runs 'python -m PACKAGE ...', not {list(args)}")
    out_r, out_w = os.pipe()
    err_r, err_w = os.pipe()
    parent = os.getpid()
    for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
        if stream is not None:
            stream.flush()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        _child(args, out_w, err_w, (out_r, err_r, *close_in_child), parent)
    os.close(out_w)
    os.close(err_w)
    return ForkedProcess(pid, out_r, err_r)


def _child(args: Sequence[str], out_w: int, err_w: int, close: Sequence[int],
           parent: int) -> None:
    """The forked child: its streams, signals and command line, then the entry point."""
    code = 1
    try:
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(out_w, 1)
        os.dup2(err_w, 2)
        for fd in (devnull, out_w, err_w, *close):
            with contextlib.suppress(OSError):
                os.close(fd)
        _die_with(parent)
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.set_wakeup_fd(-1)
        _spawned_signals()
        atexit._clear()  # the launcher's exit handlers are not the child's
        _fresh_std_streams()
        argv = [sys.executable, *args]
        _set_cmdline(argv)
        sys.argv = [args[1], *args[2:]]
        try:
            runpy.run_module(args[1], run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            code = _exit_code(exc.code)
        atexit._run_exitfuncs()
    except BaseException:  # noqa: BLE001 - reported as a crashed interpreter would
        with contextlib.suppress(BaseException):
            traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(BaseException):
                stream.flush()
        os._exit(code)


def _spawned_signals() -> None:
    """Signal dispositions and mask as a spawned child starts with them.

    The event loop's spawn resets them: nothing blocked, nothing ignored but what Python
    ignores itself.
    """
    own = {signal.SIGPIPE, signal.SIGXFSZ}  # a fresh interpreter's SIG_IGN
    for sig in signal.valid_signals():
        if sig not in own and signal.getsignal(sig) is signal.SIG_IGN:
            with contextlib.suppress(OSError, ValueError):
                signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_SETMASK, set())


def _fresh_std_streams() -> None:
    """``sys.stdout``/``stderr`` on the child's own fds 1 and 2, whatever the launcher's were.

    As a fresh interpreter's on pipes: stdout block-buffered, stderr line-buffered.
    """

    def stream(fd: int, like: object, line_buffering: bool) -> io.TextIOWrapper:
        encoding = getattr(like, "encoding", None) or "utf-8"
        raw = io.BufferedWriter(io.FileIO(fd, "w", closefd=False))  # whole writes
        return io.TextIOWrapper(raw, encoding=encoding,
                                errors="backslashreplace" if fd == 2 else "strict",
                                line_buffering=line_buffering)
    sys.stdout = sys.__stdout__ = stream(1, sys.__stdout__, False)
    sys.stderr = sys.__stderr__ = stream(2, sys.__stderr__, True)


def hold_stop_signals() -> Callable[[], None]:
    """Block :data:`STOP_SIGNALS` (one sent now waits, pending); returns ``release``.

    From the launcher's first fork until its event loop has its handlers, a SIGTERM or a
    Ctrl-C would end it with its children unreaped and its folders left; held, it is
    delivered at ``release()`` (idempotent), which the launcher calls once its event loop
    handles them, or when it gives the start up.
    """
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    released = False

    def release() -> None:
        nonlocal released
        if not released:
            released = True
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    return release


def _exit_code(code: object) -> int:
    """A ``SystemExit`` code as the interpreter turns it into an exit status."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


def _die_with(parent: int) -> None:
    """``PR_SET_PDEATHSIG`` = SIGTERM; SIGTERM now when the parent is already gone."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)


def cmdline_fits(args: Sequence[str]) -> bool:
    """Whether a child forked now can read exactly as ``python ARGS`` in ``ps``/``pgrep -f``.

    Its line is written over this process's argument and environment area
    (:func:`_set_cmdline`): it must fit there, have no argument with a space or empty (it
    could not be split back), and every environment name must be one ``putenv`` takes.
    Where not, :meth:`sitl.stack.Stack.fork` spawns instead.
    """
    argv = [sys.executable, *args]
    if any(not a or " " in a for a in argv) or \
            any(not k or "=" in k for k in os.environ):
        return False
    try:
        start, _end, env_end = _cmdline_area()
    except (OSError, ValueError, IndexError):
        return False
    return len(" ".join(argv).encode(errors="replace")) < env_end - start


def _cmdline_area() -> tuple[int, int, int]:
    """The process's ``arg_start``, ``arg_end`` and ``env_end`` (``/proc/self/stat``)."""
    with open("/proc/self/stat", "rb") as f:
        fields = f.read().rsplit(b")", 1)[1].split()
    start, end, _env_start, env_end = (int(v) for v in
                                       fields[_STAT_ARG_START:_STAT_ARG_START + 4])
    return start, end, env_end


def _set_cmdline(argv: Sequence[str]) -> None:
    """Make ``/proc/self/cmdline`` read ``argv`` (space-separated, cut to the room there is).

    The kernel reads a command line whose argument area no longer ends in NUL up to the
    first NUL of the environment area that follows (as ``setproctitle`` uses it); libc's
    environment is moved off that area first (``putenv`` copies each string).
    """
    start, end, env_end = _cmdline_area()
    try:  # libc's environment off the area first (each string copied by putenv)
        for key, value in os.environ.items():
            os.putenv(key, value)
    except (OSError, ValueError):  # a name putenv refuses ("=x" is legal in an exec's env)
        return  # the launcher's command line stays: a rename must never end the child
    room = env_end - start
    text = " ".join(argv).encode(errors="replace")[:room - 1]
    if len(text) < end - start:  # fits the argument area: NUL-padded, read as it is
        text = text.ljust(end - start - 1, b"\0")
    ctypes.memmove(start, text + b"\0", len(text) + 1)
