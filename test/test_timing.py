"""The robots' timing: decoding a timing status and summing up a run (timing.py, no ROS)."""

import numpy as np
import pytest

from sample_consensus.config import from_mapping
from sample_consensus.errors import InputError
from sample_consensus.timing import decode_timing, timing_summary

MS = 1_000_000


def _config(**changes):
    values = dict(agents=2, dimensions=1, hmax=0.5, lambda_min=0.5, lambda_max=4.0,
                  switch_every=1, steps=3, seed=1, h_min=0.2, input_delay=[0.0, 0.03])
    return from_mapping({**values, **changes})


def test_a_timing_status_decodes_and_a_hostile_one_is_refused():
    values = {"sample": "4", "sampled_ns": "1000", "command_ns": "1500"}
    assert decode_timing("agent_1", "timing", values, 2) == (1, 4, 1000, 1500)
    assert decode_timing("agent_1", "timing", {"sample": "4", "sampled_ns": "9"}, 2) == (
        1, 4, 9, None)
    for name, message, bad in [
        ("agent_7", "timing", values),                          # no such agent
        ("agent_1", "state", values),                           # not a timing
        ("agent_1", "timing", {**values, "sample": "-1"}),
        ("agent_1", "timing", {**values, "sampled_ns": "1e9"}),
        ("agent_1", "timing", {"sample": "4"}),
        ("agent_1", "timing", {**values, "command_ns": "9" * 10_000}),   # cut, then refused
    ]:
        with pytest.raises(InputError, match="timing of"):
            decode_timing(name, message, bad, 2)


def test_the_summary_measures_the_intervals_each_agent_had_and_the_command_delays():
    """Two agents, schedule t = 0, 0.3, 0.6 s; agent 1 samples k = 1 40 ms late, commands 35 ms."""
    stamps = np.array([0, 300, 600, 900]) * MS
    records = [
        (0, 0, 1000 * MS, 1010 * MS), (0, 1, 1300 * MS, 1310 * MS), (0, 2, 1600 * MS, None),
        (1, 0, 1000 * MS, 1020 * MS), (1, 1, 1340 * MS, 1375 * MS), (1, 2, 1600 * MS, 1601 * MS),
        (1, 99, 0, 0),                                              # not a sample: ignored
        (1, 1, 0, 10 ** 12),                                        # a replay: the first counts
    ]
    summary = timing_summary(records, stamps, 1.0, _config())
    assert summary["records"] == 6
    # agent 1's intervals: 0.34 and 0.26 s against 0.3: jitter 40 ms twice; agent 0's: none
    assert summary["sampling_jitter_s"]["max"] == pytest.approx(0.04)
    assert summary["interval_s"] == pytest.approx({"min": 0.26, "max": 0.34})
    assert summary["command_delay_s"]["max"] == pytest.approx(0.035)
    assert summary["command_delay_s"]["p50"] == pytest.approx(0.010)
    assert summary["certified_input_delay_s"] == 0.03
    assert summary["delay_within_certificate"] is False              # 35 ms > 30 ms
    assert summary["intervals_within_region"] is True                # [0.2, 0.5)
    tighter = timing_summary(records, stamps, 1.0, _config(h_min=0.27, input_delay=[0.0, 0.04]))
    assert tighter["delay_within_certificate"] is True
    assert tighter["intervals_within_region"] is False               # 0.26 < h_min


def test_paced_slower_the_intervals_are_counted_in_schedule_seconds():
    stamps = np.array([0, 300, 600, 900]) * MS
    records = [(0, 0, 0, 1), (0, 1, 600 * MS, 600 * MS + 1)]      # time scale 2: 0.6 s of wall
    summary = timing_summary(records, stamps, 2.0, _config())
    assert summary["interval_s"] == pytest.approx({"min": 0.3, "max": 0.3})
    assert summary["sampling_jitter_s"]["max"] == pytest.approx(0.0)
