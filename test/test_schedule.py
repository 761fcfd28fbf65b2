"""The seeded schedule shared by the simulator and the supervisor."""

import numpy as np

from conftest import CONFIG_DIR
from sample_consensus.config import load_config
from sample_consensus.schedule import draw_schedule, hmax_ns, initial_state


def test_intervals_are_whole_nanoseconds_inside_the_open_interval(small_config):
    config = small_config.replace(steps=20000)
    schedule = draw_schedule(config)
    assert schedule.h_ns.dtype == np.int64
    assert schedule.h_ns.min() >= 1 and schedule.h_ns.max() <= hmax_ns(config) - 1
    # uniform on (0, hmax): mean close to hmax/2 (standard error ~ 0.002 hmax here)
    assert abs(schedule.h_ns.mean() / hmax_ns(config) - 0.5) < 0.01
    np.testing.assert_array_equal(schedule.stamps_ns[1:], np.cumsum(schedule.h_ns))


def test_same_seed_and_run_give_the_same_schedule(small_config):
    a, b = draw_schedule(small_config, 3), draw_schedule(small_config, 3)
    np.testing.assert_array_equal(a.h_ns, b.h_ns)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert not np.array_equal(a.h_ns, draw_schedule(small_config, 4).h_ns)
    p1, v1 = initial_state(small_config, 3)
    p2, v2 = initial_state(small_config, 3)
    np.testing.assert_array_equal(p1, p2)
    assert p1.shape == (5, 2) and np.abs(p1).max() <= 1.0 and np.abs(v1).max() <= 1.0


def test_switching_every_n_samples_with_a_file():
    config = load_config(CONFIG_DIR / "example1.yaml", steps=200)
    schedule = draw_schedule(config)
    assert schedule.weights.shape == (4, 6, 6)
    index = schedule.topology_index
    assert set(index) <= {0, 1, 2, 3}
    for start in range(0, 200, 50):
        assert len(set(index[start:start + 50])) == 1
    switches = [k for k in range(200) if schedule.switches_at(k)]
    assert switches[0] == 0 and all(k % 50 == 0 for k in switches)


def test_random_topologies_switch_every_sample(small_config):
    schedule = draw_schedule(small_config)
    np.testing.assert_array_equal(schedule.topology_index, np.arange(small_config.steps))
    assert all(schedule.switches_at(k) for k in range(small_config.steps))
