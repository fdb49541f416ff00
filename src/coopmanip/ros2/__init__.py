"""ROS 2 transport: each agent as its own rclpy node, in its own process, on ros2_control's interfaces.

The layer above :mod:`coopmanip.app` (imported only by :mod:`coopmanip.cli`); ``rclpy`` and the
message packages are an optional extra (``pip install "coopmanip[ros2]"``): the rest of
coopmanip imports and runs without them, and :func:`~coopmanip.ros2.interface.require` names
the install in one line.

* :mod:`.interface`: topic names, QoS, the messages the nodes exchange, exit statuses;
* :mod:`.agent`: ``coopmanip ros2 agent BUNDLE_DIR``, one arm's compiled law from an agent
  bundle (subscribes ``<ns>/joint_states``, publishes ``<ns>/effort_controller/commands``);
* :mod:`.plant`: ``coopmanip ros2 sim SCENARIO``, the exact plant (the compiled loop with its
  agents outside it) as a node, in lockstep with the agents, written by ``run``'s pipeline;
* :mod:`.launch`: ``coopmanip ros2 run SCENARIO``, the plant and one agent process per arm on
  a domain of their own.

docs/ros2.md describes the nodes, topics and what drives a real arm.
"""

from __future__ import annotations

__all__: list[str] = []
