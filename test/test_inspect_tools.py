"""What `watch` keeps of the messages it sees: bounded, whatever a sender publishes."""

import numpy as np

from sample_consensus import protocol
from sample_consensus.config import from_mapping
from sample_consensus.inspect_tools import _TeamView
from sample_consensus.state_layout import StateLayout
from std_msgs.msg import UInt64MultiArray

CONFIG = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                           switch_every=1, steps=5, seed=1))


def _view() -> _TeamView:
    view = _TeamView()
    view.config, view.layout, view.transform = CONFIG, StateLayout.of(CONFIG), np.eye(2)
    return view


def _state(agent: int, stamp_ns: int, value: float):
    layout = StateLayout.of(CONFIG)
    return protocol.state_message(agent, stamp_ns, np.full((1, 2), value), np.zeros((1, 1)),
                                  layout)


def test_a_malformed_sample_is_ignored_and_the_next_one_shown():
    """Seen: a sample of one value raised InputError out of the callback and ended `watch`."""
    view = _view()
    view.on_sample(UInt64MultiArray(data=[7]))
    view.on_sample(protocol.sample_message(4, 4_000, 2))
    assert view.sample == 4 and view.topology_id == 2


def test_a_flood_of_instants_keeps_the_view_bounded_and_the_newest_complete():
    view = _view()
    for k in range(5000):     # every instant with one agent of three: none is ever complete
        view.on_sample(protocol.sample_message(k, k * 1000, 0))
        view.on_state(_state(0, k * 1000, 1.0))
    assert len(view.stamps) <= _TeamView.KEPT_INSTANTS
    assert len(view.states) <= _TeamView.KEPT_INSTANTS
    for agent in range(3):
        view.on_state(_state(agent, 4999 * 1000, float(agent)))
    assert view.last_complete[0] == 4999 * 1000
    assert "(sample 4999)" in view.render()
