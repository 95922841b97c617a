"""The DAQ bridge's lifecycle transitions as the operator sees them (node side: rclpy).

:class:`TransitionReports` is a mixin of :class:`hydro_daq.node.DaqNode`: every
transition's outcome is logged and kept for the diagnostics (``last_transition``,
``transition_count``: why an arming was refused; the lifecycle service only answers
true or false), an unexpected exception in a transition still leaves the rig safe
(through ``on_error``), and an invalid transition request is answered with
``success: false`` instead of stopping the executor.

Lifecycle (``rclpy.lifecycle``; ``hydro daq arm|disarm|status`` drives it; docs/rig.md)
--------------------------------------------------------------------------------------
* **configure**: load maps, calibration and limits, open the backend with every output
  safe and the enables off, create the topics. The loop runs from here on, *disarmed*:
  measurements are published and checked, commands reach nothing. A failure (bad file,
  no NI-DAQmx driver) is logged as ``configure failed: ...``, goes through the error
  transition (safe values, backend closed) and leaves the node unconfigured.
* **activate** = *arm*: refused (the reason logged and in the diagnostics) when nothing
  publishes the command topic, the newest command is too old (realtime), or the last
  measurements fail a check; from a trip, the activation acknowledges it — only once
  the measurements pass again. Then the supervisor arms and the enables switch on.
* **deactivate** = *disarm*: safe values and enables off first, then the supervisor.
* **cleanup / shutdown / error** and the process' exit: safe values before anything is
  closed (an E Series analog output keeps its last value when its task closes).

A **trip** writes the safe values in the same cycle, is logged, published at once on
``/diagnostics`` and stays while the lifecycle state stays *active*: re-arming is
``deactivate`` then ``activate`` (what ``hydro daq arm`` does).
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from typing import Any

from lifecycle_msgs.msg import Transition
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from hydro_msgs_py.errors import HydroError

__all__ = ["SUCCESS", "FAILURE", "ERROR", "TransitionReports"]

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR

_TRANSITION_LABELS = {Transition.TRANSITION_CONFIGURE: "configure",
                      Transition.TRANSITION_CLEANUP: "cleanup",
                      Transition.TRANSITION_ACTIVATE: "activate",
                      Transition.TRANSITION_DEACTIVATE: "deactivate"}


class TransitionReports:
    """The lifecycle callbacks and their outcomes for the diagnostics (a mixin of a
    ``LifecycleNode`` that defines what each transition does).

    Attributes
    ----------
    last_transition : str
        The newest outcome (``activate: refused: ...``).
    transition_count : int
    last_error : str
        The last configuration or backend error.
    """

    last_transition = ""
    transition_count = 0
    last_error = ""
    _publish_soon = False
    get_logger: Callable[[], Any]  # of the LifecycleNode (annotations only: no shadowing)
    _state_machine: Any
    # the node's transitions: what each one does
    _on_configure: Callable[[], TransitionCallbackReturn]
    _on_activate: Callable[[], TransitionCallbackReturn]
    _on_deactivate: Callable[[], TransitionCallbackReturn]
    _on_close: Callable[[str], TransitionCallbackReturn]
    _release: Callable[[], None]

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("configure", self._on_configure)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("activate", self._on_activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("deactivate", self._on_deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("cleanup", lambda: self._on_close("cleanup"))

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("shutdown", lambda: self._on_close("shutdown"))

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().error("error processing: outputs safe, backend closed; unconfigured")
        self._publish_soon = True
        return SUCCESS


    def _callback(self, label: str, body: Any) -> TransitionCallbackReturn:
        """Run a transition; an unexpected exception is logged (rclpy would turn it into
        ERROR silently) and leads through ``on_error``: safe values, backend closed."""
        try:
            return body()  # type: ignore[no-any-return]
        except HydroError as err:
            return self._failed(label, err)
        except Exception as err:  # noqa: BLE001 - a bug must still leave the rig safe
            self.get_logger().error(f"{label}: {type(err).__name__}\n{traceback.format_exc()}")
            return self._failed(label, err)

    def _guard_change_state(self) -> None:
        """An invalid transition request (activate while unconfigured, ...) raises inside
        rclpy's service callback and would stop the executor; answer it with
        ``success: false`` instead."""
        srv = getattr(self, "_service_change_state", None)
        if srv is None:
            return
        inner = srv.callback

        def guarded(req: Any, resp: Any) -> Any:
            try:
                return inner(req, resp)
            except RuntimeError as err:  # rclpy's RCLError: transition not registered
                label = req.transition.label or _TRANSITION_LABELS.get(
                    req.transition.id, str(req.transition.id))
                self._note_transition(f"{label}: not allowed in state {self.lifecycle_state()}")
                self.get_logger().warning(f"transition {label} refused in state "
                                          f"{self.lifecycle_state()}: {str(err).split(',')[0]}")
                resp.success = False
                return resp

        srv.callback = guarded

    def _log(self, level: str, text: str) -> None:
        """Log ``text`` at ``level`` (``error``, ``warning``, ``info``)."""
        log = self.get_logger()
        if level == "error":  # one call site per severity (rclpy refuses a change)
            log.error(text)
        elif level == "warning":
            log.warning(text)
        else:
            log.info(text)

    def _trigger(self, label: str, fn: Any) -> bool:
        try:
            return bool(fn() == SUCCESS)
        except RuntimeError as err:
            self.get_logger().error(f"{label}: not allowed in state {self.lifecycle_state()}: "
                                    f"{err}")
            return False

    def _note_transition(self, text: str) -> None:
        """``last_transition`` / ``transition_count`` of the diagnostics, published soon."""
        self.last_transition = text
        self.transition_count += 1
        self._publish_soon = True

    def _done(self, label: str, what: str) -> None:
        self._note_transition(f"{label}: ok")
        self.get_logger().info(f"{label}: {what}")

    def _refused(self, label: str, reason: str) -> TransitionCallbackReturn:
        self._note_transition(f"{label}: refused: {reason}")
        self.get_logger().error(f"{label} refused: {reason}")
        return FAILURE

    def _failed(self, label: str, err: BaseException) -> TransitionCallbackReturn:
        self.last_error = str(err)
        self._note_transition(f"{label}: failed: {err}")
        self.get_logger().error(f"{label} failed: {err}")
        return ERROR  # -> on_error: safe values, closed, unconfigured

    def lifecycle_state(self) -> str:
        """Label of the current lifecycle state (``unconfigured``, ``inactive``, ...)."""
        try:
            return str(self._state_machine.current_state[1])
        except Exception:  # noqa: BLE001 - diagnostics only
            return "unknown"
