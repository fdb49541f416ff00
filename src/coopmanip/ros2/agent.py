"""``coopmanip ros2 agent BUNDLE_DIR``: one arm's controller as an rclpy node, its law the bundle's compiled one.

The node loads an agent bundle (``coopmanip export-bundle``) through the compiled core's own
reader (``coopmanip_core._laws.load_agent_bundle``: ``coopmanip::loadAgentBundle``) and, for
every ``NS/joint_states`` message, steps that law inside C++ (``step_into``: no Python law
runs) and publishes the torques on ``NS/effort_controller/commands`` and the law's outputs on
``NS/coopmanip/outputs`` (:mod:`coopmanip.ros2.interface`).

Time is counted in control ticks from the first message: tick ``k`` is at the bundle's
``instant(k)`` (``t0 + (k control_every) dt``, the exact time of the in-process loop), never
read from a clock or a stamp, so the law runs on the grid its desired table has. The first
message initializes the law (as the in-process loop does at ``t = 0``). The joint names must
be the bundle's, in its order (a mismatch: one line, exit 2). A controller stop publishes a
zero-torque command and a ``/diagnostics`` ERROR with the stop, and the node exits with
:data:`~coopmanip.ros2.interface.EXIT_STOPPED` (1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from . import interface as itf

__all__ = ["LoadedBundle", "AgentEnd", "load_bundle", "AgentController", "run_agent"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadedBundle:
    """An agent bundle read by the compiled core: the law (a ``coopmanip_core._laws`` law), the
    agent, the arm's joints (names in order), the outputs' layout and the control grid."""

    directory: Path
    kind: str
    agent: int
    law: Any  # a law of coopmanip_core._laws
    joints: tuple[str, ...]
    layout: tuple[tuple[str, int], ...]  # the outputs after tau
    control_period: float  # s
    t0: float  # s
    dt: float  # s, 0 when the bundle has no grid of its run
    control_every: int

    @property
    def nv(self) -> int:
        return len(self.joints)

    def instant(self, k: int) -> float:
        """Time (s) of control tick ``k``: ``AgentBundle::instant`` (agent_bundle.hpp)."""
        if self.control_every > 0:
            return self.t0 + float(k * self.control_every) * self.dt
        return self.t0 + float(k) * self.control_period


def _joint_names(directory: Path) -> tuple[str, ...]:
    """The arm's joints in model.txt's order; every one with one position and one velocity."""
    import pinocchio as pin

    model = pin.Model()
    model.loadFromString((directory / "model.txt").read_text(encoding="ascii"))
    names = tuple(model.names[1:])
    odd = [n for j, n in zip(model.joints[1:], names) if j.nq != 1 or j.nv != 1]
    if odd:
        raise InputError(
            f"{directory}: joint {odd[0]} has not one position and one velocity; JointState carries one of each"
        )
    return names


def load_bundle(directory: str | Path) -> LoadedBundle:
    """Read a bundle; one-line :class:`InputError` for a missing folder or a bad bundle."""
    from ..sim.compiled import MISSING_HINT, available

    directory = Path(directory)
    if not (directory / "agent.txt").is_file():
        raise InputError(f"{directory}: not an agent bundle (no agent.txt); write one with `coopmanip export-bundle`")
    ok, why = available()
    if not ok:
        raise InputError(f"a bundle's law runs in the compiled core, which is unavailable ({why}); {MISSING_HINT}")
    from coopmanip_core import _laws

    try:
        b = _laws.load_agent_bundle(str(directory))
    except ValueError as e:
        raise InputError(str(e).splitlines()[0]) from None
    law = b["law"]
    layout = tuple((str(n), int(k)) for n, k in _laws.output_layout(law.create_data())[1:])
    return LoadedBundle(
        directory,
        b["kind"],
        int(b["agent"]),
        law,
        _joint_names(directory),
        layout,
        float(b["control_period"]),
        float(b["t0"]),
        float(b["dt"]),
        int(b["control_every"]),
    )


@dataclass(frozen=True)
class AgentEnd:
    """How an agent node ended: ``status`` (an ``EXIT_*`` of :mod:`.interface`), the ticks it
    answered, and the stop or the refusal (one line), if any."""

    status: int
    ticks: int
    stop: itf.AgentStop | None = None
    error: str = ""


class AgentController:
    """The law of a bundle driven by joint states: :meth:`on_joint_state` returns the torques (N m)
    and outputs of the next tick, or records the stop / refusal that ends the node."""

    def __init__(self, bundle: LoadedBundle, ns: str):
        from coopmanip_core import _laws

        self._laws = _laws
        self.bundle, self.ns = bundle, ns
        self.data = bundle.law.create_data()
        self.buf = np.empty(bundle.nv + sum(n for _, n in bundle.layout))
        self.tick = 0
        self.stop: itf.AgentStop | None = None
        self.error = ""

    def _refuse(self, what: str) -> None:
        self.error = f"{itf.joint_states_topic(self.ns)} at tick {self.tick}: {what}"

    def reading(self, names, position, velocity) -> tuple[np.ndarray, np.ndarray] | None:
        """``(q, dq)`` of a JointState's fields, or ``None`` (and :attr:`error`) when they are not
        the bundle's joints in its order."""
        names = list(names)
        if names != list(self.bundle.joints):
            self._refuse(f"joints {names} are not the bundle's {list(self.bundle.joints)} (same names, same order)")
            return None
        q, dq = np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)
        if q.size != self.bundle.nv or dq.size != self.bundle.nv:
            self._refuse(f"{q.size} positions and {dq.size} velocities for {self.bundle.nv} joints")
            return None
        return q, dq

    def step(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The command ``(tau, outputs)`` of this tick from the reading, or ``None`` on a stop."""
        L, law, d = self._laws, self.bundle.law, self.data
        t = self.bundle.instant(self.tick)
        ok = (self.tick > 0 or L.initialize(law, d, t, q, dq)) and L.step_into(law, d, t, q, dq, self.buf)
        nv = self.bundle.nv
        if ok and not np.all(np.isfinite(self.buf[:nv])):
            msg = f"agent {self.bundle.agent}: non-finite torque command at t = {t:.4f} s"
            self.stop = itf.AgentStop(self.bundle.agent, self.tick, "non_finite_command", msg, t, 0.0, "tau_cmd")
            return None
        if not ok:
            s = d.stop
            self.stop = itf.AgentStop(self.bundle.agent, self.tick, s.kind, s.message, s.time, s.value, s.quantity)
            return None
        self.tick += 1
        return self.buf[:nv], self.buf[nv:]


class _Node:
    """The rclpy side: the subscription, the publishers, the callback."""

    def __init__(self, rclpy, context, ctrl: AgentController, ns: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.ctrl, self.ns = ctrl, ns
        name = f"coopmanip_agent{ctrl.bundle.agent}"
        self.node = rclpy.create_node(name, namespace=ns, context=context)
        q = itf.qos()
        self.cmd_pub = self.node.create_publisher(Float64MultiArray, itf.command_topic(ns), q)
        self.out_pub = self.node.create_publisher(Float64MultiArray, itf.outputs_topic(ns), q)
        self.diag_pub = self.node.create_publisher(DiagnosticArray, itf.DIAGNOSTICS, q)
        self.node.create_subscription(JointState, itf.joint_states_topic(ns), self.on_joint_state, q)
        self.Float64MultiArray = Float64MultiArray
        self.done = False

    def _command(self, tau) -> None:
        msg = self.Float64MultiArray()
        msg.data = itf.float_array(tau)
        self.cmd_pub.publish(msg)

    def on_joint_state(self, msg) -> None:
        if self.done:
            return
        c = self.ctrl
        r = c.reading(msg.name, msg.position, msg.velocity)
        if r is None:
            self.done = True
            return
        tick = c.tick
        cmd = c.step(*r)
        if cmd is None:  # a controller stop: zero torque, then the diagnostic
            assert c.stop is not None
            self._command(np.zeros(c.bundle.nv))
            self.diag_pub.publish(itf.stop_diagnostic(self.ns, c.stop, self.node.get_clock().now().to_msg()))
            self.done = True
            return
        self._command(cmd[0])
        self.out_pub.publish(itf.outputs_message(tick, c.bundle.layout, cmd[1]))

    def flush(self, timeout: float = 2.0) -> None:
        """Wait (at most ``timeout`` s) until the last messages are acknowledged (reliable QoS)."""
        from rclpy.duration import Duration

        for p in (self.cmd_pub, self.out_pub, self.diag_pub):
            p.wait_for_all_acked(Duration(seconds=timeout))


def run_agent(directory: str | Path, ns: str | None = None, on_ready=None) -> AgentEnd:
    """Run the node of bundle ``directory`` under namespace ``ns`` (default ``/agent<i>``) until a
    stop, a refusal, or SIGINT / SIGTERM (a ``KeyboardInterrupt``: the normal end, status 0).
    ``on_ready(bundle, ns)`` is called once the node exists."""
    rclpy = itf.require()
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    bundle = load_bundle(directory)
    ns = itf.namespace(ns, bundle.agent)
    ctrl = AgentController(bundle, ns)
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = _Node(rclpy, context, ctrl, ns)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node.node)
        if on_ready is not None:
            on_ready(bundle, ns)
        try:
            while not node.done:
                executor.spin_once(timeout_sec=0.1)
        except KeyboardInterrupt:
            return AgentEnd(itf.EXIT_OK, ctrl.tick)
        node.flush()
        if ctrl.error:
            return AgentEnd(itf.EXIT_BAD_INPUT, ctrl.tick, error=ctrl.error)
        return AgentEnd(itf.EXIT_STOPPED, ctrl.tick, ctrl.stop)
    finally:
        if node is not None:
            node.node.destroy_node()
        context.try_shutdown()
