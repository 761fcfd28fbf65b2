"""Sampled-data consensus of double integrators under nonuniform sampling and switching topology.

The core modules (design, certificate, dynamics, topology, schedule, simulate, config) import no
ROS code; the node modules (agent, supervisor, protocol, launch) are thin layers over them.
"""

__version__ = "0.1.0"
