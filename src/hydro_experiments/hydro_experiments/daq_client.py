"""Talking to a running ``daq_node``: its lifecycle services and its diagnostics.

What ``ros2 lifecycle get/set`` and ``ros2 topic echo /diagnostics`` would do, for
machines with only pip-installed ROS (no ros2cli): a short-lived node in its own rclpy
context calls ``<node>/get_state`` and ``<node>/change_state`` (lifecycle_msgs) and
keeps the newest ``/diagnostics`` status the node publishes (``hydro<node>``), where the
supervisor's state, the trip and the reason of a refused transition are (a
``ChangeState`` answer is only true or false). Used by ``hydro daq`` and by
``hydro launch --source daq``; rclpy is imported when a client is made.

Service calls are retried within the timeout (a Fast DDS reply can be lost while the
server has not yet discovered the client's reply reader); a ``change_state`` whose
reply is lost, or whose retry is refused because the first try (a slow configure on a
busy machine) already got there, is judged by the state the node is in afterwards.
"""

from __future__ import annotations

import os
import threading
import time
from types import TracebackType
from typing import Any

from hydro_msgs_py.errors import HydroError

__all__ = ["DaqClient", "DaqUnreachable", "TRANSITIONS", "GOALS"]

#: Transition labels and ids (lifecycle_msgs/msg/Transition).
TRANSITIONS = {"configure": 1, "cleanup": 2, "activate": 3, "deactivate": 4}
#: The primary state each transition leads to when it succeeds.
GOALS = {"configure": "inactive", "cleanup": "unconfigured", "activate": "active",
         "deactivate": "inactive"}
_DIAG_TIMEOUT = 2.0  # [s] the node publishes at 2 Hz and after every transition


class DaqUnreachable(HydroError):
    """The daq node's lifecycle services did not answer within the timeout."""


class DaqClient:
    """Lifecycle services and diagnostics of one daq node (a context manager).

    Parameters
    ----------
    node
        Fully qualified name of the daq node (``/daq``).
    timeout
        Longest wait for the node's services [s].
    """

    def __init__(self, node: str = "/daq", *, timeout: float = 5.0) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.srv import ChangeState, GetState
        from rclpy.executors import SingleThreadedExecutor

        from hydro_msgs_py import interface as hi

        self.node_name = node if node.startswith("/") else "/" + node
        self.timeout = float(timeout)
        self._ChangeState, self._GetState = ChangeState, GetState
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self._node = rclpy.create_node(f"hydro_daq_client_{os.getpid()}",
                                       context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._get = self._node.create_client(GetState, f"{self.node_name}/get_state")
        self._change = self._node.create_client(ChangeState, f"{self.node_name}/change_state")
        self._status_name = f"hydro{self.node_name}"
        self._status: dict[str, Any] | None = None
        self._status_count = 0
        self._cond = threading.Condition()
        self._node.create_subscription(DiagnosticArray, hi.DIAGNOSTICS, self._on_diagnostics,
                                       hi.DIAGNOSTICS_QOS)

    # ------------------------------------------------------------------ plumbing
    def _on_diagnostics(self, msg: Any) -> None:
        for st in msg.status:
            if st.name == self._status_name:
                values = {kv.key: kv.value for kv in st.values}
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                status = {"level": level, "message": st.message,
                          "hardware_id": st.hardware_id, **values}
                with self._cond:
                    self._status = status
                    self._status_count += 1
                    self._cond.notify_all()

    def _spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def _call(self, client: Any, request: Any, timeout: float) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if not client.service_is_ready():
                self._spin(0.05)
                continue
            future = client.call_async(request)
            self._executor.spin_until_future_complete(
                future, timeout_sec=min(1.0, max(0.05, end - time.monotonic())))
            if future.done() and future.result() is not None:
                return future.result()
            client.remove_pending_request(future)
        return None

    # ------------------------------------------------------------------ queries
    def state(self) -> str:
        """The node's lifecycle state label (``unconfigured``, ``inactive``, ``active``...).

        Raises
        ------
        DaqUnreachable
            When ``<node>/get_state`` does not answer within the timeout.
        """
        reply = self._call(self._get, self._GetState.Request(), self.timeout)
        if reply is None:
            raise DaqUnreachable(
                f"no answer from {self.node_name}/get_state within {self.timeout:g} s (is the "
                f"daq node running, in ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
                f"on this host?)")
        return str(reply.current_state.label)

    def status(self, *, newer_than: int = -1, transition: str = "",
               timeout: float = _DIAG_TIMEOUT) -> dict[str, Any] | None:
        """The newest diagnostics of the node (``None`` if none came within ``timeout``).

        ``newer_than``: wait for a status whose ``transition_count`` is larger (the one
        published after a transition); ``transition``: and whose ``last_transition`` is
        about that transition (``configure``, ...).
        """
        end = time.monotonic() + timeout
        while True:
            with self._cond:
                st = self._status
            if (st is not None and int(st.get("transition_count", "0")) > newer_than
                    and st.get("last_transition", "").startswith(f"{transition}")):
                return st
            if time.monotonic() >= end:
                return st if newer_than < 0 and not transition else None
            self._spin(0.05)

    def transition_count(self, *, timeout: float = _DIAG_TIMEOUT) -> int:
        """``transition_count`` of the newest diagnostics (waits up to ``timeout`` for the
        first one; -1 if none came)."""
        st = self.status(timeout=timeout)
        return int(st.get("transition_count", "-1")) if st else -1

    def change(self, label: str) -> tuple[bool, str]:
        """Ask for a transition; ``(succeeded, reason)`` — the reason from the diagnostics
        published after it (the node's log line), empty if none came.

        Raises
        ------
        DaqUnreachable
            When neither ``change_state`` nor ``get_state`` answers.
        """
        from lifecycle_msgs.msg import Transition

        if not self._change.wait_for_service(timeout_sec=self.timeout):
            raise DaqUnreachable(f"no {self.node_name}/change_state within {self.timeout:g} s "
                                 f"(is the daq node running, in ROS_DOMAIN_ID="
                                 f"{os.environ.get('ROS_DOMAIN_ID', '0')} on this host?)")
        before = self.transition_count()
        start_state = self.state()
        # by id only: a transition the state does not have is then answered by the node
        # (with its reason in the diagnostics), not refused silently by the label look-up
        request = self._ChangeState.Request(transition=Transition(id=TRANSITIONS[label]))
        reply = self._call(self._change, request, self.timeout)
        if reply is None:  # the reply may be lost: the state tells
            ok = self.state() == GOALS[label]
        elif not reply.success and start_state != GOALS[label]:
            # a slow transition (configure on a busy machine) outlasts the first try; the
            # retry is refused in the state the first one reached: the state tells
            ok = self.state() == GOALS[label]
        else:
            ok = bool(reply.success)
        st = self.status(newer_than=before, transition=f"{label}:", timeout=2 * _DIAG_TIMEOUT)
        reason = ""
        if st is not None:
            reason = st.get("last_transition", "")
            for prefix in (f"{label}: refused: ", f"{label}: failed: ", f"{label}: "):
                if reason.startswith(prefix):
                    reason = reason[len(prefix):]
                    break
        return ok, reason

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        try:
            self._executor.shutdown(timeout_sec=1.0)
            self._node.destroy_node()
        finally:
            self._context.try_shutdown()

    def __enter__(self) -> DaqClient:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
