"""The contract of a sensor kind: what its one module states, so that the engine can use it
without knowing it.

A kind is a frozen dataclass deriving from :class:`Sensor`; an instance is a *configured
sensor*: its **structure** (which of its channels the robot carries: how many cables and
whether over pulleys, which inclinometers), fixed by plain fields, and the user's
**settings** of it (noise, priors, acceptance bounds, topics, nominal values), declared on
its fields with :func:`~cable_calibration.setting.setting` under their full dotted names
(``noise.tilt``, ``prior.gamma_sigma``) and collected by the settings table from
:data:`~.table.KINDS`. The packed parameter vector, the sparse measurement model and every
cache depend on the structure alone (:meth:`Sensor.structure`); the settings ride along for
the rooms that need them (the prior, acceptance, the dwell averaging, the published names).

What a kind states (each a method or class attribute of :class:`Sensor`, documented there):

- its **rows**: one measurement per row at each rest pose (:meth:`~Sensor.row_labels`), the
  unit a person reads them in (:attr:`~Sensor.reading_shown`), its noise groups
  (:class:`NoiseGroup`: one variance component each, ``calibration.noise.<name>``);
- its **reading model** at N poses (:meth:`~Sensor.evaluate`): the predicted readings (N,
  rows), their Jacobian by the pose increment (N, rows, 6; dp then dw, frame A, as in
  :mod:`~cable_calibration.model.kinematics`) and by the geometry in the sparse per-row
  layout of :mod:`~cable_calibration.model.sparse_model` (N, rows, width: the entries of the
  parameters its :meth:`~Sensor.jacobian_table` names; not formed when a pose solve asks for
  the pose's alone); readings that are not compared by
  their plain difference (angles modulo a turn, rotation vectors as rotations) say how
  (:meth:`~Sensor.difference`), and their Jacobians are those of that difference;
- the **parameters it adds** to the packed vector (:class:`ParameterBlock`: names, units,
  how they are published as ``geometry.<name>`` and ``calibration.std.<name>``), their
  nominal values, domain (:meth:`~Sensor.check_values`), priors (:meth:`~Sensor.prior_sigmas`)
  and acceptance bounds (:meth:`~Sensor.deviation_bounds`);
- its part of the **gauge** (:meth:`~Sensor.fixes`: which of :data:`GAUGE_DIRECTIONS` its
  readings pin) and how its own parameters move along a free gauge direction
  (:meth:`~Sensor.gauge_motion`);
- the **change groups** a change of the robot is named with (:class:`ChangeGroup`);
- its **dwell averaging** (:class:`Stream`: which topic, message type and adapter of
  ``msg_adapters`` feed it, and the count, steadiness and noise rules of
  :mod:`~cable_calibration.online.rest_poses` that apply to its samples), and the names a
  rest pose's reading of it is saved under (:attr:`~Sensor.record_fields`).

``docs/sensors.md`` says how to add a kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Hashable, NamedTuple

import numpy as np

# The frame changes that may leave every reading unchanged (the gauge), in this order (the
# first seven are the gauge of the cables with two inclinometers, as they always were):
# frames A and B moved and turned, their rotations about their own axes (A's about the
# vertical, then A's tilt; B's about its x, y and z axes).
GAUGE_DIRECTIONS = (
    "translation of A along x",
    "translation of A along y",
    "translation of A along z",
    "rotation of A about the vertical",
    "translation of B along x",
    "translation of B along y",
    "translation of B along z",
    "tilt of A about its x axis",
    "tilt of A about its y axis",
    "rotation of B about its x axis",
    "rotation of B about its y axis",
    "rotation of B about its z axis",
)
A_TILT = (GAUGE_DIRECTIONS[7], GAUGE_DIRECTIONS[8])
B_ROTATION = GAUGE_DIRECTIONS[9:12]


@dataclass(frozen=True)
class ParameterBlock:
    """A run of the packed geometry vector that one sensor owns, published as one parameter.

    ``name``: ``geometry.<name>`` and ``calibration.std.<name>`` (e.g.
    ``inclinometer_bias``). ``labels``: each entry's name in the vector (``bias1``,
    ``bias2``; unique over the whole vector). ``units``: each entry's unit (``m``, ``rad``
    or ``""`` for a factor); an entry in metres counts as a length for the acceptance rules
    (``acceptance.max_std``, ``acceptance.max_deviation``). ``scalar``: published as one
    double, not a list. ``tail``: placed after every kind's other blocks (the pulley radii,
    which came after the inclinometers' before the sensors were modules: files keep that
    order). ``shown``: how a person is shown an entry (factor on the value, unit), e.g.
    (1e3, "mm"). ``description``: the published parameter's meaning. ``registration``: an
    outside frame's registration (its nominal is only the solver's start: its metre entries
    are not judged by ``acceptance.max_deviation``)."""

    name: str
    labels: tuple[str, ...]
    units: tuple[str, ...]
    scalar: bool = False
    tail: bool = False
    shown: tuple[float, str] = (1e3, "mm")
    description: str = ""
    registration: bool = False

    @property
    def size(self) -> int:
        return len(self.labels)


@dataclass(frozen=True)
class NoiseGroup:
    """Rows of one sensor whose standard deviations one variance component scales
    (:mod:`~cable_calibration.estimation.noise_components`): ``name`` as published
    (``calibration.noise.<name>``), ``label`` in words, ``rows`` among the sensor's rows,
    ``unit`` of its per-sample noise and the noise one sample is set to have
    (``configured``: the sensor's ``noise.*`` setting)."""

    name: str
    label: str
    rows: tuple[int, ...]
    unit: str
    configured: float


@dataclass(frozen=True)
class ChangeGroup:
    """A small group of parameters that can change together, for change detection: ``name``
    in words, ``style`` how its change is said (``offset``: one length; ``point``: a point
    moved, labels ``x y z``; ``mounting``: frame B turned, a rotation vector; ``frame``: a
    frame moved, ``x y z`` then a rotation vector; ``angles``: angles named by their labels;
    ``slip``: one angle's zero slipped), ``cable`` (0-based; -1 for none), ``labels`` of its
    coordinates and ``basis`` (P, d): how a change of its d coordinates moves the layout's P
    parameters, to first order."""

    name: str
    style: str
    cable: int
    labels: tuple[str, ...]
    basis: np.ndarray


@dataclass(frozen=True)
class Stream:
    """One stream of samples a rest pose averages (:mod:`~cable_calibration.online.rest_poses`),
    besides the cable lengths that make the dwell: ``name`` (for counts and reasons:
    ``rejected_<name>_silent``), the sensor's ``rows`` its channels fill, where its messages
    come from (``topic``: "" for the cables' JointState, ``message`` type, the ``adapter``
    function of ``msg_adapters``
    that turns one message into the channels' values and its keyword ``options``), and the
    rules: ``noise`` (one sample's standard deviation, a floor of the spread), ``min_samples``
    (fewer in a dwell: the sensor was silent), ``max_spread`` (a robust spread above it: the
    platform was not at rest; reason ``rejected_<unsteady>``), ``chart`` (None: the samples
    are averaged as they are; else a function of a dwell's samples (N, channels) giving their
    coordinates around the first, where they are averaged, and the map of a mean of those back
    to a reading: angles, :func:`~.swivels.around_first_angle`; rotations,
    :func:`~.registration.around_first_rotation`)."""

    name: str
    rows: tuple[int, ...]
    topic: str
    message: str
    adapter: str
    options: tuple[tuple[str, Any], ...]
    noise: float
    min_samples: int
    max_spread: float
    unsteady: str
    chart: Callable | None = None

    def around_first(self, values: np.ndarray):
        """A dwell's samples (N, channels) in the coordinates they are averaged in, and the map
        of a mean of them back to a reading (:attr:`chart`; the identity without one)."""
        return (values, lambda mean: mean) if self.chart is None else self.chart(values)


class PosesAt(NamedTuple):  # (a named tuple: built at every model evaluation, a frozen dataclass costs more)
    """The poses a model is evaluated at: ``position`` (N, 3, metres, B's origin in A),
    ``rotation`` (N, 3, 3, B to A) and the cables' ``inv_stretch`` (N, m; one over the
    stretch factors ``1 + T / EA``; None: rigid)."""

    position: np.ndarray
    rotation: np.ndarray
    inv_stretch: np.ndarray | None = None


class Sensor:
    """The base of every sensor kind (see the module docstring). Subclasses are frozen
    dataclasses; the methods below are what the engine calls."""

    kind: ClassVar[str]  # the kind's name: its key in the table, the sensor set and a geometry
    title: ClassVar[str]  # its rows' heading in words ("Cables", "Inclinometers")
    reading_shown: ClassVar[tuple[float, str]]  # how a person reads its rows: factor, unit (1e6, "um")
    rms_name: ClassVar[str]  # calibration.residual_rms_<rms_name>
    record_fields: ClassVar[tuple[str, str, str]]  # a rest pose's values, sigmas and counts as saved
    plain_difference: ClassVar[bool] = True  # its readings compared as model - measured (:meth:`difference`)

    # --- structure ----------------------------------------------------------------------
    def configured(self) -> "Sensor | None":
        """The sensor its settings configure (its structure from them: which of its channels
        have a topic), or None when they configure none. Raises
        :class:`~cable_calibration.errors.ConfigError` for settings that contradict each other."""
        return self

    def mismatch(self, _cables) -> str | None:
        """Why it cannot measure a robot of these ``cables`` (configured; e.g. swivel encoders
        on point anchors), in words, or None."""
        return None

    def difference(self, model: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Its readings compared: the residuals of the ``model``'s against the ``measured``
        (..., its rows). ``model - measured``; a kind whose readings are angles or rotations
        overrides it (and sets :attr:`plain_difference` False)."""
        return model - measured

    def structure(self) -> Hashable:
        """What the packed vector and the model depend on (not the settings)."""
        raise NotImplementedError

    @classmethod
    def of_structure(cls, structure: Hashable) -> "Sensor":
        """The sensor of that structure with the default settings."""
        raise NotImplementedError

    def row_labels(self) -> tuple[str, ...]:
        """Each row in words, for messages and the report."""
        raise NotImplementedError

    @property
    def rows(self) -> int:
        return len(self.row_labels())

    def noise_groups(self) -> tuple[NoiseGroup, ...]:
        raise NotImplementedError

    # --- parameters ---------------------------------------------------------------------
    def blocks(self) -> tuple[ParameterBlock, ...]:
        """The parameter blocks it adds to the packed vector, in their order."""
        raise NotImplementedError

    def nominal_values(self) -> np.ndarray:
        """Its own parameters' nominal values (its blocks' entries, concatenated), from its
        settings."""
        raise NotImplementedError

    def check_values(self, values: np.ndarray) -> None:
        """Raise :class:`~cable_calibration.errors.GeometryError` for values outside the
        model's domain (a wider one than plausible: the solver must be free to try steps)."""

    def check_readings(self, readings: np.ndarray) -> None:
        """Raise :class:`~cable_calibration.errors.InputError` for readings (N, rows) the
        model cannot hold (finite values are checked for every sensor)."""

    def prior_sigmas(self) -> np.ndarray:
        """Prior standard deviation of each of its entries around the nominal (0: none)."""
        raise NotImplementedError

    def published(self, values: np.ndarray) -> dict[str, Any]:
        """Its parameters as published: block name -> a float (a scalar block) or a list."""
        out, at = {}, 0
        for b in self.blocks():
            part = values[at : at + b.size]
            out[b.name] = float(part[0]) if b.scalar else part.tolist()
            at += b.size
        return out

    def from_published(self, values: dict[str, Any], prefix: str) -> np.ndarray:
        """Its own parameters read back from published ``values`` (``prefix`` + block name);
        a block a file lacks (written before it existed) takes its nominal values."""
        nominal, out, at = self.nominal_values(), [], 0
        for b in self.blocks():
            given = values.get(prefix + b.name)
            out.append(nominal[at : at + b.size] if given is None else np.ravel(np.asarray(given, dtype=float)))
            at += b.size
        return np.concatenate(out) if out else np.zeros(0)

    def published_std(self, _values: np.ndarray, std: np.ndarray) -> dict[str, Any]:
        """Its standard deviations ``std`` in the published layouts of its blocks, at its
        estimate ``values`` (a layout that is a function of the value needs it)."""
        return self.published(std)

    def std_from_published(self, values: dict[str, Any], prefix: str, _own: np.ndarray) -> np.ndarray:
        """Its packed standard deviations back from published ``values`` (``prefix`` + block
        name), at its estimate ``own``."""
        parts = [np.ravel(np.asarray(values[prefix + b.name], dtype=float)) for b in self.blocks()]
        return np.concatenate(parts) if parts else np.zeros(0)

    @classmethod
    def found_in(cls, _values: dict[str, Any], _prefix: str) -> "Sensor | None":
        """The sensor of this kind that published ``values`` show (default settings), or None
        when they show none."""
        return None

    def deviation_bounds(self) -> tuple[tuple[str, float, str], ...]:
        """Acceptance bounds on the change from the nominal of its blocks that are not
        lengths (lengths share ``acceptance.max_deviation``): (block name, largest change,
        the words of a refusal: ``"inclinometer bias"``)."""
        return ()

    # --- gauge --------------------------------------------------------------------------
    def fixes(self) -> frozenset[str]:
        """The gauge directions (:data:`GAUGE_DIRECTIONS`) its readings pin."""
        return frozenset()

    def gauge_motion(self, _geometry, values: np.ndarray, _direction: str) -> np.ndarray:
        """How its own parameters move along a free gauge ``direction`` (unit speed, to
        first order), for :func:`~cable_calibration.estimation.identifiability.gauge_basis`:
        zero for parameters that no frame change moves."""
        return np.zeros(len(values))

    def reframed(
        self, _geometry, values: np.ndarray, _base_shift, _base_turn, _platform_shift, _platform_turn
    ) -> np.ndarray:
        """Its own parameters once the frame convention re-expresses A (new origin at
        ``base_shift`` (3, m, in old A), new axes ``base_turn`` (3, 3, its columns the new axes
        in old A)) and B (``platform_shift``, ``platform_turn``: None where B keeps its axes),
        the same readings explained (``geometry``: before the change,
        :func:`~cable_calibration.model.convention.to_convention`); those that no frame
        change moves stay."""
        return values

    # --- the reading model --------------------------------------------------------------
    def jacobian_table(self, layout) -> np.ndarray:
        """(rows, width) integer table: row r names the parameters (indices into
        ``layout``'s vector) of the entries :meth:`evaluate` writes for row r; -1: none."""
        raise NotImplementedError

    def evaluate(self, geometry, values: np.ndarray, poses: PosesAt, out_values, out_pose, out_geometry) -> None:
        """Write the model at ``poses`` into views of the sensor set's arrays: readings
        ``out_values`` (N, rows), their pose Jacobian ``out_pose`` (N, rows, 6) and the
        entries of their geometry Jacobian ``out_geometry`` (N, rows, width, zeros on entry)
        in :meth:`jacobian_table`'s layout. ``values``: its own parameters. ``out_geometry``
        None: the pose-only model (a pose solve's), the readings and pose Jacobian by exactly
        the same arithmetic, the geometry Jacobian's entries not formed."""
        raise NotImplementedError

    def evaluate_geometry(self, geometry, values: np.ndarray, poses: PosesAt, _pose_jacobian, out_geometry) -> None:
        """Write only the entries of the geometry Jacobian (``out_geometry`` as in :meth:`evaluate`,
        the same bits) at poses whose readings and pose Jacobian (``_pose_jacobian``, N, rows, 6:
        its rows) are at hand (a pose solve's last evaluation). By default :meth:`evaluate` into
        scratch arrays; a kind may skip the rest."""
        n, rows = out_geometry.shape[:2]
        self.evaluate(geometry, values, poses, np.empty((n, rows)), np.empty((n, rows, 6)), out_geometry)

    def change_groups(self, _geometry, _layout) -> tuple[ChangeGroup, ...]:
        """The groups of its parameters a change of the robot is named with."""
        return ()

    # --- messages and dwells ------------------------------------------------------------
    def streams(self) -> tuple[Stream, ...]:
        """The streams a rest pose averages for its rows."""
        return ()
