"""What the ROS 2 nodes agree on: topic names, QoS, the messages, the agent's exit statuses.

Per agent, under its namespace ``NS`` (default ``/agent<i>``):

* ``NS/joint_states`` (``sensor_msgs/JointState``): the arm's joints, positions (rad) and
  velocities (rad/s), in the bundle's joint order; what ros2_control's
  ``joint_state_broadcaster`` publishes on a real arm, the plant node in simulation;
* ``NS/effort_controller/commands`` (``std_msgs/Float64MultiArray``): one torque per joint
  (N m), in the same order; what ``forward_command_controller`` /
  ``effort_controllers/JointGroupEffortController`` takes;
* ``NS/coopmanip/outputs`` (``std_msgs/Float64MultiArray``): the tick and the law's logged
  outputs (its layout in ``layout.dim``: ``tick``, then one dimension per output, labelled by
  name); the simulated plant logs them as ``run`` does; a real arm ignores the topic;
* ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): a controller stop (level ERROR, the
  law's stop: kind, time, value, quantity, tick), after a zero-torque command.

The simulated plant adds ``/clock`` (``rosgraph_msgs/Clock``). Every topic is reliable, keep
last 10, volatile: in lockstep at most one message per topic is outstanding.
"""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = [
    "INSTALL_HINT",
    "EXIT_OK",
    "EXIT_STOPPED",
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "AgentStop",
    "require",
    "namespace",
    "joint_states_topic",
    "command_topic",
    "outputs_topic",
    "DIAGNOSTICS",
    "CLOCK",
    "qos",
    "float_array",
    "outputs_message",
    "read_outputs",
    "stop_diagnostic",
    "read_stop",
]

#: One line: how to get what the ros2 verbs need.
INSTALL_HINT = (
    'the ROS 2 verbs need rclpy and its messages: install the extra with `pip install "coopmanip[ros2]"` '
    "(PyPI's ros-kilted-* wheels; `make test` installs it too)"
)

#: ``coopmanip ros2 agent`` exit statuses.
EXIT_OK = 0  # ended by SIGINT or SIGTERM (the normal end of a controller)
EXIT_STOPPED = 1  # the law stopped: a zero-torque command and a diagnostic were published
EXIT_BAD_INPUT = 2  # the bundle, the joints (names, order, sizes) or an option: one line
EXIT_INTERNAL = 3  # a bug

DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"


def require():
    """Import rclpy and the message packages, or an :class:`InputError` with :data:`INSTALL_HINT`."""
    try:
        import diagnostic_msgs.msg  # noqa: F401
        import rclpy
        import rosgraph_msgs.msg  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    except ImportError as e:
        raise InputError(f"{INSTALL_HINT}; missing: {e.name or e}") from None
    return rclpy


def namespace(ns: str | None, agent: int) -> str:
    """The agent's namespace: ``ns`` (a leading ``/`` added, a trailing one dropped), default ``/agent<i>``."""
    if ns is None or ns == "":
        return f"/agent{agent}"
    ns = "/" + ns.strip("/")
    if ns == "/" or not all(p and (p[0].isalpha() or p[0] == "_") for p in ns[1:].split("/")):
        raise InputError(f"--ns {ns!r}: give a ROS 2 namespace such as /left_arm (names start with a letter)")
    if not all(c.isalnum() or c in "_/" for c in ns):
        raise InputError(f"--ns {ns!r}: a ROS 2 namespace has letters, digits, _ and / only")
    return ns


def joint_states_topic(ns: str) -> str:
    return f"{ns}/joint_states"


def command_topic(ns: str) -> str:
    return f"{ns}/effort_controller/commands"


def outputs_topic(ns: str) -> str:
    return f"{ns}/coopmanip/outputs"


def qos():
    """Reliable, keep last 10, volatile (lockstep: one outstanding message per topic)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=10,
        durability=DurabilityPolicy.VOLATILE,
    )


def float_array(x) -> array.array:
    """``x`` as the ``array('d')`` a ``float64[]`` message field holds (bit for bit)."""
    a = array.array("d")
    a.frombytes(np.ascontiguousarray(x, dtype=np.float64).tobytes())
    return a


def outputs_message(tick: int, layout, values):
    """``NS/coopmanip/outputs`` of control tick ``tick``: ``layout`` [(name, size)], ``values`` their
    concatenation (the law's outputs after tau)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="tick", size=1, stride=1)] + [
        MultiArrayDimension(label=str(name), size=int(n), stride=int(n)) for name, n in layout
    ]
    msg.data = float_array(np.concatenate(([float(tick)], np.asarray(values, dtype=float))))
    return msg


def read_outputs(msg) -> tuple[int, list[tuple[str, int]], np.ndarray]:
    """``(tick, layout, values)`` of an outputs message (``ValueError`` when it is not one)."""
    dims = [(d.label, int(d.size)) for d in msg.layout.dim]
    data = np.frombuffer(memoryview(msg.data).cast("B"), dtype=np.float64) if len(msg.data) else np.zeros(0)
    if not dims or dims[0] != ("tick", 1) or sum(n for _, n in dims) != data.size:
        raise ValueError("not a coopmanip outputs message (layout: tick, then the outputs)")
    return int(data[0]), dims[1:], data[1:].copy()


@dataclass(frozen=True)
class AgentStop:
    """An agent's controller stop at control tick ``tick`` (the law's ``ControllerStop``: ``kind``,
    ``message``, ``time`` s, ``value``, ``quantity``; ``kind = "non_finite_command"`` for a
    non-finite torque)."""

    agent: int
    tick: int
    kind: str
    message: str
    time: float
    value: float
    quantity: str


def stop_diagnostic(ns: str, stop: AgentStop, stamp=None):
    """The ``/diagnostics`` message of a controller stop (level ERROR, hardware_id = ``ns``)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    st = DiagnosticStatus(
        level=DiagnosticStatus.ERROR,
        name=f"coopmanip agent {stop.agent}",
        message=stop.message,
        hardware_id=ns,
    )
    fields = {
        "agent": str(stop.agent),
        "tick": str(stop.tick),
        "kind": stop.kind,
        "time": repr(float(stop.time)),
        "value": repr(float(stop.value)),
        "quantity": stop.quantity,
    }
    st.values = [KeyValue(key=k, value=v) for k, v in fields.items()]
    msg = DiagnosticArray(status=[st])
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def read_stop(status) -> AgentStop | None:
    """The :class:`AgentStop` a ``DiagnosticStatus`` carries, or ``None`` for another status."""
    if not status.name.startswith("coopmanip agent "):
        return None
    v = {kv.key: kv.value for kv in status.values}
    try:
        return AgentStop(
            int(v["agent"]),
            int(v["tick"]),
            v["kind"],
            status.message,
            float(v["time"]),
            float(v["value"]),
            v.get("quantity", ""),
        )
    except (KeyError, ValueError):
        return None
