"""
The input-delay table and figure of docs/delay.md, recomputed: `python docs/delay_study.py`.

For the paper's two examples: the largest delay bound tau_max certified for the paper's gains
(as printed, and Algorithm 1's unrounded ones), for the gain `synthesize` finds without delay and
for one synthesised for a delay, with h_min = tau_max and with h_min = hmax / 2, and the
certified rates at tau_max / 2; then the rate against tau_max (docs/figures/delay_rate.png).
Takes 20 to 30 minutes on 2 cores (every point is a bisection over SDPs).
"""

import sys
from pathlib import Path

import numpy as np

from sample_consensus.delay import DelayRegion, certify_gain, largest_input_delay
from sample_consensus.delay import synthesize_delayed
from sample_consensus.design import Region, design_gain
from sample_consensus.plots import delay_rate_figure
from sample_consensus.synthesis import synthesize

EXAMPLES = {
    "Example 1": (Region(3.0, 0.3, 6.0), [0.0009, 0.1093]),
    "Example 2": (Region(1.0, 5.0, 60.0), [0.0013, 0.032]),
}


def _gains(region, printed):
    gains = {
        "paper, printed": np.array([printed]),
        "paper, unrounded": design_gain(region).gain.reshape(1, 2),
        "synthesised without delay": synthesize(region).gain,
    }
    h_min = region.hmax / 2
    bound, _, _ = largest_input_delay(gains["paper, printed"], region, h_min)
    delayed = synthesize_delayed(DelayRegion(region, bound, h_min))
    gains[f"synthesised for tau_max = {bound * 1e3:.1f} ms"] = delayed.gain
    return gains


def _row(name, label, gain, region):
    cells = [name, label, "[" + ", ".join(f"{v:.5g}" for v in gain.ravel()) + "]"]
    for h_min in (None, region.hmax / 2):
        bound, _, certificate = largest_input_delay(gain, region, h_min)
        if certificate is None:
            cells += ["none", "-"]
            continue
        half = DelayRegion(region, bound / 2, bound / 2 if h_min is None else h_min)
        _, at_half = certify_gain(gain, half)
        cells += [f"{bound * 1e3:.1f} ms", f"{at_half.certified_rate:.4g} /s"]
    return "| " + " | ".join(cells) + " |"


def main(figure: Path) -> None:
    print("| example | gain | K | tau_max, h_min = tau_max | rate at tau_max/2 "
          "| tau_max, h_min = hmax/2 | rate at tau_max/2 |")
    print("|---|---|---|---|---|---|---|")
    panels = {}
    for name, (region, printed) in EXAMPLES.items():
        gains = _gains(region, printed)
        for label, gain in gains.items():
            print(_row(name, label, gain, region), flush=True)
        curves = {}
        h_min = region.hmax / 2
        for label in ("paper, printed", list(gains)[-1]):
            bound, _, _ = largest_input_delay(gains[label], region, h_min)
            taus = np.linspace(0.0, 1.25 * bound, 11)
            rates = [certify_gain(gains[label], DelayRegion(region, tau, h_min))[1].certified_rate
                     for tau in taus]
            curves[label] = (taus, rates)
        panels[f"{name}, h in [{h_min:g}, {region.hmax:g}) s"] = curves
    delay_rate_figure(panels, figure)
    print(f"wrote {figure}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/figures/delay_rate.png"))
