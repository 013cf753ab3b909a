"""The controller's ``follow_path`` action server (nav2_msgs/action/FollowPath), a thin rclpy shell.

The bookkeeping (which goal is active, how it ends, the feedback values) is
:class:`~asoc_ugv_control.goal_tracker.GoalTracker`'s; this class wires rclpy's
:class:`~rclpy.action.ActionServer` to it without blocking the control loop: a
goal is accepted and executed at once, its path handed to the controller like a
``/path`` message (tagged with the goal's key), and its execute callback only
awaits a future that the control tick resolves when the goal ends (``succeed``,
``abort`` or ``canceled`` are called from the tick). Works under the node's
EventsExecutor and in lock-step (the tick is the state's callback there).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from nav2_msgs.action import FollowPath
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.task import Future

from asoc_ugv_sim import interface

from .goal_tracker import CancelTag, Ending, ErrorCode, GoalTracker
from .path_tracker import Output

__all__ = ["FollowPathServer"]


class FollowPathServer:
    """Serve ``follow_path`` on ``node``.

    Parameters
    ----------
    node : Node
        The controller node.
    submit : callable
        ``(raw nav_msgs/Path bytes, tag) -> None``: hand a goal's path to the controller.
    stop : callable
        ``(tag) -> None``: the active stop (an empty path tagged ``tag``), for a cancel or a failed goal.
    """

    def __init__(self, node: Node, submit: Callable[[bytes, Any], None], stop: Callable[[Any], None]) -> None:
        self._node = node
        self._submit = submit
        self._stop = stop
        self.goals = GoalTracker()
        self._handles: dict[bytes, Any] = {}  # goal key -> ServerGoalHandle, until it ends
        self._results: dict[bytes, Future] = {}  # goal key -> its result, awaited by the execute callback
        self._feedback = FollowPath.Feedback()
        self.server = ActionServer(node, FollowPath, interface.FOLLOW_PATH, execute_callback=self._execute,
                                   goal_callback=self._on_goal, handle_accepted_callback=self._on_accepted,
                                   cancel_callback=self._on_cancel)

    # -- rclpy callbacks ---------------------------------------------------------------------------

    def _on_goal(self, goal: Any) -> GoalResponse:
        ids = {"controller_id": goal.controller_id, "goal_checker_id": goal.goal_checker_id,
               "progress_checker_id": goal.progress_checker_id}
        named = ", ".join(f"{k} {v!r}" for k, v in ids.items() if v)
        self._node.get_logger().info(f"follow_path goal: {len(goal.path.poses)} poses"
                                     + (f" ({named} ignored: one controller, its own checkers)" if named else ""))
        return GoalResponse.ACCEPT

    def _on_accepted(self, handle: Any) -> None:
        key = bytes(handle.goal_id.uuid)
        self._handles[key] = handle
        self._results[key] = Future()
        handle.execute()  # EXECUTING now; the execute callback awaits the result
        path = handle.request.path
        xy = np.array([(p.pose.position.x, p.pose.position.y) for p in path.poses], dtype=float).reshape(-1, 2)
        self.end(self.goals.accept(key, xy))
        if self.goals.active == key:
            self._submit(serialize_message(path), key)
        else:  # rejected at once (an empty path): stop, as Nav2 does when a goal fails
            self._stop(CancelTag(key))

    async def _execute(self, handle: Any) -> Any:
        key = bytes(handle.goal_id.uuid)
        result = await self._results[key]
        del self._results[key]
        return result

    def _on_cancel(self, handle: Any) -> CancelResponse:
        key = bytes(handle.goal_id.uuid)
        if not self.goals.cancel(key):
            return CancelResponse.REJECT
        self._node.get_logger().info("follow_path goal canceled: stopping")
        self._stop(CancelTag(key))
        return CancelResponse.ACCEPT

    # -- from the control tick ---------------------------------------------------------------------

    def observe(self, out: Output, stopped: bool) -> None:
        """One tracker output (``stopped``: its stop is at rest): end the goals it decides."""
        endings, stop = self.goals.observe(out.taken, out.ended, stopped)
        self.end(endings)
        if stop:  # a goal's path was rejected: stop, as Nav2 does when a goal fails
            self._stop(CancelTag(endings[-1].key))

    def preempt(self, why: str) -> None:
        """Another input takes the vehicle: the active goal ends aborted."""
        self.end(self.goals.preempt(why))

    def feedback(self, now_ns: int, pose: np.ndarray, speed: float) -> None:
        """Publish the active goal's feedback if due at ``now_ns`` [ns] (control time)."""
        values = self.goals.feedback(now_ns, pose, speed)
        handle = self._handles.get(self.goals.active)
        if values is None or handle is None:
            return
        self._feedback.distance_to_goal, self._feedback.speed = values
        handle.publish_feedback(self._feedback)

    def end(self, endings: list[Ending]) -> None:
        """Set the goals' terminal states and results."""
        log = self._node.get_logger()
        for e in endings:
            handle = self._handles.pop(e.key, None)
            if handle is None:
                continue
            state = e.state
            if state == "canceled" and not handle.is_cancel_requested:
                state = "aborted"
            if handle.is_active:
                {"succeeded": handle.succeed, "canceled": handle.canceled, "aborted": handle.abort}[state]()
            text = f"follow_path goal {state}" + (f" ({ErrorCode(e.error_code).name}: {e.error_msg})"
                                                  if e.error_code or e.error_msg else "")
            if state == "aborted" and e.error_code != ErrorCode.NONE:  # one call site per severity (rclpy)
                log.error(text)
            else:
                log.info(text)
            self._results[e.key].set_result(FollowPath.Result(error_code=e.error_code, error_msg=e.error_msg))

    def shutdown(self) -> None:
        """The node ends: the active goal ends aborted, the server is destroyed."""
        self.end(self.goals.shutdown())
        self.server.destroy()
