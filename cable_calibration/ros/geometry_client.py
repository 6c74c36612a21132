"""The client helper: the geometry a calibration node publishes, for a controller
(importable as ``cable_calibration.client``).

A :class:`GeometryClient` lives in the controller's node. It reads the calibration node's
published parameters once over its parameter services (``geometry.*``, ``calibration.std.*``,
``calibration.updates`` ...; and any settings the controller needs, e.g. ``robot.mass``),
then follows ``/parameter_events``: the node sets its published parameters atomically, so
one event carries a whole update, and the client applies each event whole, never a part.
:attr:`GeometryClient.current` is the latest :class:`PublishedGeometry` (values, standard
deviations, ``calibration.updates`` as its version); ``on_update`` is called with each new
one (a change of the geometry or of its version), on the controller's executor.

Until a read completes with no update arriving in the meantime, and whenever the client
cannot trust the events to carry on from its values, events are not applied: the client reads
everything again, every ``RETRY_S``. That is the first read; the calibration node declaring
its parameters again (a restart: events of new parameters); and an event whose
``calibration.updates`` is not the next version (events were lost, as when a controller
stalls past the 1000 events its subscription keeps, or came out of order with a read: the
node publishes only the values that changed, so applying it could mix two updates). A read an
update interrupted is still one consistent snapshot (the node answers a read and sets an
update each in one callback of its single-threaded executor), newer than the read before it:
it is installed meanwhile, so that a node publishing updates faster than a read completes (a
loaded machine) still gives the controller a geometry, at most ``RETRY_S`` (plus a read) old.

A read not answered within ``READ_TIMEOUT_S`` (doubling at each read abandoned in a row, up
to ``READ_TIMEOUT_MAX_S``) is asked again, its late answer ignored: Fast DDS drops a service's
response when the server has not yet matched the reader of a client it has just heard from,
which a loaded machine makes likely, and a node that ends with a request pending never
answers it. Before, one lost answer left the client reading for ever, deaf to every event.

::

    from cable_calibration.client import GeometryClient

    client = GeometryClient(node, "cable_calibration", on_update=lambda g: print(g.version))
    ...
    if client.current is not None:
        geometry = client.current.at(stamp)  # offsets moved on by the creep the node follows
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from rcl_interfaces.msg import ParameterEvent, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_parameter_events

from ..io.params_files import NODE_NAME
from ..io.published import CABLE_GEOMETRY_NAMES, CABLE_STD_NAMES, SENSOR_NAMES, geometry_from_values, std_from_values
from ..model.geometry import Geometry
from ..online.drift import advanced

VERSION = "calibration.updates"
FIGURES = (VERSION, "calibration.status", "calibration.offset_rates", "calibration.last_update_stamp")
RETRY_S = 0.5  # s of wall time between tries of the first read
READ_TIMEOUT_S = 3.0  # s of wall time a read may take before it is asked again (the first time)
READ_TIMEOUT_MAX_S = 30.0  # s: the longest it may take after reads abandoned in a row


@dataclass(frozen=True)
class PublishedGeometry:
    """A geometry as the calibration node published it: ``geometry``; ``std`` (in the order
    of :meth:`Geometry.to_vector`, m and rad; NaN: not available, the nominal's);
    ``version`` (``calibration.updates``: updates installed, 0 for the nominal); ``status``;
    the creep it follows (``offset_rates`` m/s, from ``updated_at`` s of stamp time); and
    ``values``, every published value by name."""

    geometry: Geometry
    std: np.ndarray
    version: int
    status: str
    offset_rates: np.ndarray
    updated_at: float
    values: dict[str, Any] = field(repr=False)

    @classmethod
    def of(cls, values: dict[str, Any]) -> "PublishedGeometry":
        geometry = geometry_from_values(values)
        return cls(
            geometry,
            std_from_values(values, geometry),
            int(values[VERSION]),
            str(values["calibration.status"]),
            np.asarray(values["calibration.offset_rates"], dtype=float),
            float(values["calibration.last_update_stamp"]),
            dict(values),
        )

    def at(self, stamp: float) -> Geometry:
        """The geometry at ``stamp`` (s): its offsets moved on by the creep it follows."""
        return advanced(self.geometry, self.offset_rates, stamp - self.updated_at)

    def same_as(self, other: "PublishedGeometry | None") -> bool:
        """Whether ``other`` publishes the same geometry under the same version."""
        if other is None or other.version != self.version:
            return False
        names = {n for n in (*self.values, *other.values) if n.startswith("geometry.")}
        return all(
            n in self.values and n in other.values and np.array_equal(self.values[n], other.values[n]) for n in names
        )


class GeometryClient:
    """Follows the geometry node ``target`` (its name with its namespace, e.g.
    ``robot7/cable_calibration``) publishes, from inside ``node`` (see the module
    docstring). ``settings``: more of the node's parameters to read once (read-only
    settings, in :attr:`settings` once read)."""

    def __init__(
        self,
        node,
        target: str = NODE_NAME,
        on_update: Callable[[PublishedGeometry], None] | None = None,
        settings: Sequence[str] = (),
    ):
        self.node = node
        self.target = "/" + target.strip("/")
        self.on_update = on_update
        self.current: PublishedGeometry | None = None
        self.settings: dict[str, Any] = {}
        self.events_applied = 0
        # every robot publishes the cables' and the figures; the other sensors' where it has them
        self._published = frozenset([*CABLE_GEOMETRY_NAMES, *CABLE_STD_NAMES, *SENSOR_NAMES, *FIGURES])
        self._wanted = list(dict.fromkeys([*self._published, *settings]))
        self._names = self._wanted  # those of them the node declares, once listed
        self._values: dict[str, Any] = {}
        self._following = False  # applying events (after a read completed undisturbed; the timer off)
        self._reading = False
        self._interrupted = False  # an update came while the read under way was asked
        self._read_started = 0.0  # time.monotonic() when the read under way was asked
        self._timeout = READ_TIMEOUT_S
        self._pending = None  # the future of the read's call under way
        self.reads_abandoned = 0  # reads asked again because no answer came in time
        self.events_skipped = 0  # events not applied: not the next version (everything read again)
        self._params = AsyncParameterClient(node, self.target)
        node.create_subscription(ParameterEvent, "/parameter_events", self._on_event, qos_profile_parameter_events)
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # not the controller's (simulated) clock
        self._retry = node.create_timer(RETRY_S, self._read, clock=steady)

    @property
    def ready(self) -> bool:
        return self.current is not None

    @property
    def reading(self) -> bool:
        """Whether a read of the node's parameters is under way (asked, not yet answered)."""
        return self._reading

    def _read(self) -> None:
        """Ask which of the other sensors' names the node declares, then for every name (again,
        until a read completes undisturbed). (A parameter service answers a request naming one
        undeclared parameter with no values at all, so the names are listed first.)"""
        if self._reading:
            if time.monotonic() - self._read_started < self._timeout:
                return
            self._abandon()
        if not self._params.services_are_ready():
            return
        self._reading, self._interrupted = True, False
        self._read_started = time.monotonic()
        prefixes = sorted({n.rsplit(".", 1)[0] for n in SENSOR_NAMES})
        self._call(self._params.list_parameters(prefixes), self._on_listed)

    def _call(self, future, then: Callable) -> None:
        self._pending = future
        future.add_done_callback(lambda done: self._answered(done, then))

    def _answered(self, future, then: Callable) -> None:
        if future is not self._pending or future.cancelled():
            return  # the answer of a read abandoned: a newer one is under way, or will be
        self._pending = None
        then(future)

    def _abandon(self) -> None:
        """No answer to the read under way in time (lost, or late: see the module docstring):
        forget it, and give the next one longer."""
        future, self._pending = self._pending, None
        self._reading = False
        self.reads_abandoned += 1
        self.node.get_logger().warn(
            f"no answer from {self.target}'s parameter services within {self._timeout:g} s: asking again"
        )
        self._timeout = min(2.0 * self._timeout, READ_TIMEOUT_MAX_S)
        if future is not None:
            future.cancel()  # the service client forgets the request

    def _on_listed(self, future) -> None:
        listed = set(future.result().result.names) if future.result() is not None else set()
        self._names = [n for n in self._wanted if n not in SENSOR_NAMES or n in listed]
        self._call(self._params.get_parameters(self._names), self._on_read)

    def _on_read(self, future) -> None:
        self._reading = False
        self._timeout = READ_TIMEOUT_S  # answered
        values = future.result().values if future.result() is not None else []
        missing = any(v.type == ParameterType.PARAMETER_NOT_SET for v in values)
        if missing or len(values) != len(self._names):
            return  # not everything is declared yet: the timer reads again
        if not self._interrupted:
            self._following = True  # undisturbed: from now on the events keep the values
            self._retry.cancel()
        # (else an update came meanwhile: this snapshot is installed, and the timer reads again)
        read = {n: parameter_value_to_python(v) for n, v in zip(self._names, values)}
        self.settings = {n: v for n, v in read.items() if n not in self._published}
        self._values = {n: v for n, v in read.items() if n in self._published}
        self._install()

    def _on_event(self, event: ParameterEvent) -> None:
        if event.node != self.target:
            return
        if event.new_parameters or event.deleted_parameters:  # declared again: read everything again
            self._read_again()
            return
        published = self._published
        changed = {p.name: parameter_value_to_python(p.value) for p in event.changed_parameters if p.name in published}
        if not changed:
            return
        if not self._following:
            self._interrupted = True  # (a read asked before this event is older than it: read again)
            return
        if VERSION in changed and changed[VERSION] != self.current.version + 1:
            self.events_skipped += 1
            self._read_again()  # events lost, or older than the read: this one's values may not follow on
            return
        self._values.update(changed)  # the whole event at once
        self.events_applied += 1
        self._install()

    def _read_again(self) -> None:
        """Stop applying events; read everything again, every ``RETRY_S`` until a read completes
        undisturbed."""
        self._interrupted = True
        if self._following:
            self._following = False
            self._retry.reset()  # (cancelled while following: a running timer is not pushed back)

    def _install(self) -> None:
        """The values now as the current geometry; ``on_update`` if it is a new one."""
        published = PublishedGeometry.of(self._values)
        if published.same_as(self.current):
            self.current = published  # the same geometry (its figures may have moved)
            return
        self.current = published
        if self.on_update is not None:
            self.on_update(published)
