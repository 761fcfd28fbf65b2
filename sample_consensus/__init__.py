"""
Sampled-data consensus of double integrators under nonuniform sampling and switching topology.

The core modules (design, certificate, dynamics, topology, schedule, simulate, config) and the
protocol's state machines (lockstep) import no ROS code; the node modules (agent, supervisor,
protocol) are thin layers over them.
"""

__version__ = "0.1.0"
