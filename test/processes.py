"""Finding and ending the processes a test started, by PID."""

import os
import signal
import subprocess
import time
from pathlib import Path


def processes_mentioning(text: str) -> list[int]:
    """PIDs whose command line contains ``text`` (each child's names the run's params file)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if text in cmdline and int(entry.name) != os.getpid():
                found.append(int(entry.name))
    return found


def end(process: subprocess.Popen, marker: str, interrupt: bool = True) -> None:
    """SIGINT the launcher (it ends its children), then SIGKILL whatever is left of the run."""
    try:
        if interrupt and process.poll() is None:
            process.send_signal(signal.SIGINT)
            process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10)
        for pid in processes_mentioning(marker):
            os.kill(pid, signal.SIGKILL)


def finish(processes: list[subprocess.Popen], timeout: float = 90) -> list[tuple]:
    """(exit code, stdout, stderr) of each process; kill by PID whatever still runs at the end."""
    results = []
    deadline = time.monotonic() + timeout
    try:
        for process in processes:
            try:
                out, err = process.communicate(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
                out, err = process.communicate(timeout=10)
                raise AssertionError(f"{process.args} did not end within {timeout} s; its stderr:\n{err}") from None
            results.append((process.returncode, out, err))
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(10)
    return results
