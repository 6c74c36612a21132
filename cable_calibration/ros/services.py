"""The node's services (``std_srvs/Trigger``, in the node's namespace): ``~/calibrate_now``,
``~/reset``, ``~/apply``, ``~/reject`` and ``~/save``.

Each answers in every lifecycle state, with a refusal that says why where the state does not
allow it, and never raises: an exception out of a service callback would end the node.
``~/calibrate_now`` and ``~/save`` are coroutines that wait (for their identification, for
their report) while the executor goes on serving messages and the parameter services.
"""

from __future__ import annotations

from typing import Callable

from rclpy.callback_groups import ReentrantCallbackGroup
from std_srvs.srv import Trigger

from ..io.params_files import write_params_file
from .report_writer import ReportWriter


class NodeServices:
    """The services of a :class:`~.node.CalibrationNode` (see the module docstring), served
    from the node's state as it is at each call."""

    def __init__(self, node):
        self._node = node
        self._log = node.get_logger()
        # ~/calibrate_now is a coroutine that waits for its identification: a group of its own
        # (reentrant, so that calls queue in the node, not in DDS), lest it hold the default
        # group, which serves the parameter services and the other services meanwhile.
        node.create_service(Trigger, "~/calibrate_now", self._calibrate_now, callback_group=ReentrantCallbackGroup())
        for name, serve in (("reset", self._reset), ("apply", self._apply), ("reject", self._reject)):
            node.create_service(Trigger, f"~/{name}", self._guarded(name, serve))
        # ~/save waits for its report, written on a thread (seconds): a coroutine too.
        node.create_service(Trigger, "~/save", self._save, callback_group=ReentrantCallbackGroup())
        self._reports = ReportWriter(node)

    def _guarded(self, name: str, serve: Callable):
        """``serve`` answering a failure, logged, where it raises: an exception out of a
        service callback would end the node."""

        def call(request, response):
            try:
                return serve(request, response)
            except Exception as err:
                self._log.error(f"~/{name} failed: {type(err).__name__}: {err}")
                response.success, response.message = False, f"~/{name} failed: {type(err).__name__}: {err}"
                return response

        return call

    # Each service callback below takes rclpy's (request, response); a Trigger request holds
    # nothing, so it is named _request for the linter.
    def _refuse(self, response, need_active: bool) -> bool:
        """Fill ``response`` with a refusal if the lifecycle state does not allow the call;
        returns whether it did."""
        node = self._node
        if node.calibrator is None:
            response.success, response.message = False, f"the node is {node.lifecycle_label()}: configure it first"
        elif need_active and not node.active:
            response.success = False
            response.message = f"the node is {node.lifecycle_label()}: the geometry is held; activate it first"
        else:
            return False
        return True

    async def _calibrate_now(self, _request, response):
        # A coroutine: while its identification runs (or waits for the one before it), the
        # executor goes on serving messages and the parameter services; the response is sent
        # with the decision of this call's own job.
        if self._refuse(response, need_active=True):
            return response
        cal = self._node.calibrator
        n, need = len(cal.window), cal.poses_needed()
        if n < need:
            response.success, response.message = False, f"not enough poses: {n} in the window, {need} needed"
            return response
        response.success, response.message = await self._node.identifications.request()
        return response

    def _reset(self, _request, response):
        if self._refuse(response, need_active=True):
            return response
        node = self._node
        node.calibrator.reset()
        node.store.save(node.calibrator)
        node.publish_state()
        self._log.info("reset: back to the nominal geometry, window cleared")
        response.success, response.message = True, "back to the nominal geometry, window cleared"
        return response

    def _apply(self, _request, response):
        if self._refuse(response, need_active=True):
            return response
        node = self._node
        if node.candidates is None:
            response.success = False
            response.message = "acceptance.auto_apply is true: accepted estimates are applied as they come"
            return response
        response.success, response.message = node.candidates.apply()
        if response.success:
            node.store.save(node.calibrator)
        if node.calibrator.events:
            node.announce_events()
        node.publish_state()  # geometry.*, calibration.* and candidate.* in one set
        # (rclpy refuses one logging call site used at two severities)
        if response.success:
            self._log.info(f"~/apply: {response.message}")
        else:
            self._log.warning(f"~/apply: {response.message}")
        return response

    def _reject(self, _request, response):
        if self._refuse(response, need_active=False):
            return response
        node = self._node
        if node.candidates is None:
            response.success, response.message = False, "acceptance.auto_apply is true: there are no candidates"
            return response
        response.success, response.message = node.candidates.reject()
        node.publish_state()
        return response

    async def _save(self, _request, response):
        """The published geometry as a params file (answered with its path), and the
        calibration report of it and the window beside it (its page's path logged)."""
        if self._refuse(response, need_active=False):
            return response
        node = self._node
        path = node.settings.params_output()
        name = node.get_fully_qualified_name().lstrip("/")
        # The geometry in use and its figures; a candidate is not saved (it waits for ~/apply).
        values = {k: v for k, v in node.current_parameters().items() if not k.startswith("candidate.")}
        try:
            write_params_file(path, values, node_name=name, header=f"{name}: geometry saved by ~/save")
        except OSError as err:
            response.success, response.message = False, f"cannot write {path}: {err}"
            return response
        response.success, response.message = True, str(path)
        try:
            done = self._reports.start(values, node.calibrator, node.settings, node.settings.report_output())
        except Exception as err:  # the report is a courtesy: the params file is saved
            self._log.error(f"~/save: no report: {type(err).__name__}: {err}")
            return response
        ok, text = await done
        if ok:
            self._log.info(f"~/save: {path} written, and the calibration report {text}")
        else:
            self._log.warning(f"~/save: {path} written; no report: {text}")
        return response
