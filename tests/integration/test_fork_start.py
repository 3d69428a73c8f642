"""Fork start (issue 15, ``sitl/forked.py``): ``gcs fly`` forks its simulator and autopilot
from its own warm interpreter instead of spawning two fresh ones.

The forked children must be the spawned ones in every way a user or a test sees: the same
flight to the bit, the same command lines (``ps``, ``pgrep -f``), stopped by the launcher's
SIGTERM and by its death (SIGKILL: ``PR_SET_PDEATHSIG``), the same exit codes and error
lines; ``BA_FORK_START=0`` spawns them as before.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from support import free_udp_port
from test_process_signals import (
    GONE_TIMEOUT_S,
    _stat,
    alive,
    children_of,
    launch,
    wait_children,
)

CLOCK_FIELDS = ("wall_time_s", "real_time_factor")
FLY = ["-m", "gcs", "fly", "paper-disturbance", "--realtime", "--duration", "120"]


def _fly(tmp_path: Path, fork: str, *extra: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, BA_FORK_START=fork)
    return subprocess.run([sys.executable, "-m", "gcs", "fly", "paper-stabilization", *extra],
                          capture_output=True, text=True, timeout=120.0, cwd=tmp_path, env=env,
                          stdin=subprocess.DEVNULL)


def _summary(text: str) -> dict:
    summary = json.loads(text)
    for key in CLOCK_FIELDS:
        summary.pop(key)
    return summary


def test_forked_and_spawned_children_fly_the_same_flight(tmp_path: Path) -> None:
    forked = _fly(tmp_path, "1", "--tlog", str(tmp_path / "forked.tlog"))
    spawned = _fly(tmp_path, "0", "--tlog", str(tmp_path / "spawned.tlog"))
    assert forked.returncode == 0, forked.stderr
    assert spawned.returncode == 0, spawned.stderr
    assert forked.stderr == spawned.stderr == ""
    summary = _summary(forked.stdout)
    assert summary["settle_time_euler_s"] == 1.539474 and summary["samples"] == 381
    assert _summary(spawned.stdout) == summary
    for name in ("forked", "spawned"):  # each log complete: the law re-run matches it
        replay = subprocess.run([sys.executable, "-m", "gcs", "check-replay",
                                 str(tmp_path / f"{name}.tlog")], capture_output=True,
                                text=True, timeout=120.0)
        assert replay.returncode == 0 and "PASS" in replay.stdout, replay.stdout + replay.stderr


@pytest.mark.timeout(180)
@pytest.mark.parametrize("fork", ["1", "0"])
def test_children_have_the_spawned_command_lines_and_stop_on_sigterm(
        fork: str, tmp_path: Path, launched: list, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BA_FORK_START", fork)
    proc = launch(FLY, tmp_path)
    kids = wait_children(proc, ["sitl serve", "-m autopilot"])
    launched.append((proc, kids))
    assert len(kids) == 2, kids
    lines = sorted(cmd.strip() for cmd in kids.values())
    assert lines[0].startswith(f"{sys.executable} -m autopilot --sim tcp:127.0.0.1:"), lines
    assert lines[1].startswith(f"{sys.executable} -m sitl serve --host 127.0.0.1 --port "), lines
    assert "--lockstep" not in lines[1] and "--altitude-m 100.0" in lines[1]
    for pid in kids:  # forked: one line, written as setproctitle does; spawned: NUL-separated
        raw = Path(f"/proc/{pid}/cmdline").read_bytes().rstrip(b"\0")
        assert (b"\0" not in raw) is (fork == "1"), raw
    time.sleep(1.0)  # flying
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60.0)
    assert alive(kids) == {}, f"left running: {kids}"
    text = err.decode(errors="replace")
    assert proc.returncode == 128 + signal.SIGTERM and "Traceback" not in text, text
    assert "gcs fly: stopped by SIGTERM" in text, text


@pytest.mark.timeout(180)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_as_the_children_are_forked_stops_them_and_leaves_no_folder(
        sig: signal.Signals, tmp_path: Path, launched: list,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Before its event loop runs (the first ~0.3 s), ``gcs fly`` holds its stop signals."""
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setenv("BA_FORK_START", "1")
    monkeypatch.setenv("TMPDIR", str(temp))  # where its log folder is made
    proc = launch(["-m", "gcs", "fly", "paper-stabilization", "--tlog",
                   str(tmp_path / "f.tlog")], tmp_path)
    deadline = time.monotonic() + 60.0
    kids: dict[int, str] = {}
    while not kids and proc.poll() is None and time.monotonic() < deadline:
        kids = children_of(proc.pid)  # the first fork
        time.sleep(0.001)
    launched.append((proc, dict(kids)))
    assert kids, "no child seen"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60.0)
    text = err.decode(errors="replace")
    assert proc.returncode == 128 + sig and "Traceback" not in text, text
    said = "gcs fly: interrupted" if sig == signal.SIGINT else "gcs fly: stopped by SIGTERM"
    assert said in text, text  # as a Ctrl-C or a SIGTERM at that moment of a spawned start
    deadline = time.monotonic() + GONE_TIMEOUT_S
    while any(_stat(pid) is not None for pid in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [pid for pid in kids if _stat(pid) is not None] == [], "a child left, or a zombie"
    assert list(temp.iterdir()) == [], "folders left"


def test_gcs_main_called_from_a_program_spawns(tmp_path: Path) -> None:
    """``gcs.cli.main`` from Python (here under a redirected stdout) never forks the caller."""
    script = textwrap.dedent("""
        import contextlib, io, json, sys
        import sitl.stack
        forks = []
        real = sitl.stack.Stack.fork
        sitl.stack.Stack.fork = lambda self, *a, **k: forks.append(1) or real(self, *a, **k)
        from gcs.cli import main
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(["fly", "paper-stabilization"])
        summary = json.loads(out.getvalue())
        print(json.dumps({"code": code, "forks": len(forks),
                          "settle": summary["settle_time_euler_s"]}))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=120.0, cwd=tmp_path, env=dict(os.environ, BA_FORK_START="1"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"code": 0, "forks": 0, "settle": 1.539474}


def test_an_environment_name_putenv_refuses_gives_spawned_children(tmp_path: Path) -> None:
    """``=odd=1`` is legal in an exec's environment, not for putenv: the flight still flies."""
    env = {k: v for k, v in os.environ.items() if k}
    r = subprocess.run(["env", "=odd=1", sys.executable, "-m", "gcs", "fly",
                        "paper-stabilization"], capture_output=True, text=True,
                       timeout=120.0, cwd=tmp_path, env=dict(env, BA_FORK_START="1"),
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["settle_time_euler_s"] == 1.539474


STACK_SCRIPT = textwrap.dedent("""
    import asyncio, json, os, sys
    from pathlib import Path
    from sitl.stack import Stack

    from sitl.processes import ChildError

    stack = Stack(gcs_port=int(sys.argv[1]), sim_args=sys.argv[2:])
    forked = stack.fork()

    async def main():
        try:
            await stack.start()
        except ChildError as exc:
            print(json.dumps({"forked": forked, "error": str(exc)}))
            return
        pids = [stack.sim.process.pid, stack.autopilot.process.pid]
        lines = [Path(f"/proc/{p}/cmdline").read_bytes().decode() for p in pids]
        parents = [int(Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[1])
                   for p in pids]
        await stack.stop()
        codes = [stack.sim.process.returncode, stack.autopilot.process.returncode]
        print(json.dumps({"forked": forked, "lines": lines, "parents": parents,
                          "me": os.getpid(), "codes": codes, "port": stack.sim_port}))

    asyncio.run(main())
""")


@pytest.mark.parametrize("fork", ["1", "0"])
def test_stack_fork_then_start_adopts_the_children(fork: str) -> None:
    """``Stack.fork`` before the loop, ``Stack.start`` in it: children of this process,
    their lines read, SIGTERM'd to exit code 0 by ``Stack.stop``; off: spawned instead."""
    out = _stack_script(fork)
    assert out["forked"] is (fork == "1")
    assert out["parents"] == [out["me"]] * 2
    assert out["codes"] == [0, 0]
    sim, autopilot = (line.replace("\0", " ").strip() for line in out["lines"])
    assert sim.startswith(f"{sys.executable} -m sitl serve --host 127.0.0.1 --port "
                          f"{out['port']} --system-id 1 --lockstep"), sim
    assert autopilot.startswith(f"{sys.executable} -m autopilot --sim tcp:127.0.0.1:"
                                f"{out['port']} "), autopilot


def _stack_script(fork: str, *args: str) -> dict:
    r = subprocess.run([sys.executable, "-c", STACK_SCRIPT, str(free_udp_port()), *args],
                       capture_output=True, text=True, timeout=120.0,
                       env=dict(os.environ, BA_FORK_START=fork))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_a_forked_child_that_fails_says_what_the_spawned_one_says() -> None:
    forked = _stack_script("1", "--init-euler-deg", "1,2")
    spawned = _stack_script("0", "--init-euler-deg", "1,2")
    assert forked["forked"] is True and spawned["forked"] is False
    assert forked["error"] == spawned["error"], (forked, spawned)
    assert forked["error"].startswith("simulator exited with code 2: "), forked


def _masks(pid: int) -> tuple[str, str]:
    status = Path(f"/proc/{pid}/status").read_text()
    fields = dict(line.split(":\t", 1) for line in status.splitlines() if ":\t" in line)
    return fields["SigIgn"].strip(), fields["SigBlk"].strip()


@pytest.mark.timeout(180)
def test_forked_children_start_with_the_signals_of_spawned_ones(tmp_path: Path,
                                                                launched: list) -> None:
    """A launcher that ignores SIGQUIT (a background job of a shell): neither child does."""
    seen = {}
    for fork in ("1", "0"):
        proc = subprocess.Popen([sys.executable, *FLY], cwd=tmp_path, start_new_session=True,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, env=dict(os.environ, BA_FORK_START=fork),
                                preexec_fn=lambda: signal.signal(signal.SIGQUIT, signal.SIG_IGN))
        kids = wait_children(proc, ["sitl serve", "-m autopilot"])
        launched.append((proc, kids))
        seen[fork] = sorted((("sitl serve" in cmd), _masks(pid)) for pid, cmd in kids.items())
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60.0)
    assert seen["1"] == seen["0"], seen
    quit_bit = 1 << (signal.SIGQUIT - 1)
    assert all(not int(ign, 16) & quit_bit for _, (ign, _blk) in seen["1"]), seen
