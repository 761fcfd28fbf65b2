"""
The supervisor's start-up certificate on a loaded machine: OpenBLAS's threads against one.

    python benchmarks/blas_threads.py [--trials 6] [--hogs 2]

With ``--hogs`` processes spinning on the CPU (a test suite's other processes, a simulator
beside the team), each trial is a fresh process that certifies Example 1's gain once, as a
supervisor does before sample 0: with numpy's and scipy's OpenBLAS at their default thread
count, and then limited to one (sample_consensus/blas.py, what every node and the CLI do).
Trials alternate; the median and the maximum of each are printed, and their ratios.
"""

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

CERTIFY = """
import sys, time
from sample_consensus.certificate import certify
from sample_consensus.config import load_config
from sample_consensus.design import controller
if sys.argv[1] == "one":
    from sample_consensus.blas import one_blas_thread
    one_blas_thread()
config = load_config(sys.argv[2])
gain, transform = controller(config.region)
start = time.perf_counter()
certify(gain, transform, config.region)
print(time.perf_counter() - start)
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--hogs", type=int, default=2)
    args = parser.parse_args()
    config = Path(__file__).resolve().parents[1] / "config" / "example1.yaml"
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.hogs)]
    seconds = {"default": [], "one": []}
    try:
        for _ in range(args.trials):
            for threads in seconds:
                out = subprocess.run([sys.executable, "-c", CERTIFY, threads, str(config)],
                                     capture_output=True, text=True, timeout=600, check=True)
                seconds[threads].append(float(out.stdout))
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    print(f"certificate of {config.name} beside {args.hogs} CPU hogs, {args.trials} trials each")
    print(f"{'BLAS threads':<14}{'median s':>10}{'max s':>10}")
    for threads, values in seconds.items():
        print(f"{threads:<14}{statistics.median(values):>10.3f}{max(values):>10.3f}")
    default, one = seconds["default"], seconds["one"]
    print(f"default / one: median {statistics.median(default) / statistics.median(one):.1f}x, "
          f"max {max(default) / max(one):.1f}x")


if __name__ == "__main__":
    main()
