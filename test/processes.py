"""Finding and ending the processes a test started, by PID."""

import os
import signal
import subprocess
import time

from sample_consensus.launch import processes_mentioning  # noqa: F401 (the tests' import)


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
                process.send_signal(signal.SIGUSR1)   # a node dumps its stacks (faulthandler)
                time.sleep(1.0)
                process.kill()
                out, err = process.communicate(timeout=10)
                raise AssertionError(
                    f"{process.args} did not end within {timeout} s; its stderr:\n{err}"
                ) from None
            results.append((process.returncode, out, err))
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(10)
    return results
