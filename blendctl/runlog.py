"""Per-trial run logs of the 1 kHz control loop, stored as MCAP.

One trial is one MCAP file holding:

* ``/step``: the control steps, in batches: one message per flush of the writer's buffer (up to
  :data:`DEFAULT_FLUSH_ROWS` steps, fewer before an event and at the end), a ROS 2 message
  (schema encoding ``ros2msg``, message encoding ``cdr``) of schema
  ``blendctl_msgs/msg/Step<n>BoBatch`` (:func:`step_batch_msgdef`)::

      uint64[] stamp_ns
      blendctl_msgs/Step<n>Bo[] steps
      ================================================================================
      MSG: blendctl_msgs/Step<n>Bo
      float32[32] pqm
      float32[6] wrench_cmd
      ...

  ``steps[i]`` is the step at simulated time ``stamp_ns[i]``; the nested row type is the field
  layout (one ``float32[k] name`` line per field, in row order) and the reader takes it from
  the file. Every field being a fixed-size ``float32`` array, the CDR payload is the 4-byte
  little-endian encapsulation header ``00 01 00 00``, ``uint32 n``, 4 bytes of padding (if
  ``n > 0``), the ``n`` stamps as ``uint64``, ``uint32 n`` again and the ``n`` rows as
  ``float32``, row-major: the writer's buffer as it is. The message's log time is its first
  step's (``stamp_ns[0]``), its sequence number the index of that step in the run, so
  ``/step`` and ``/events`` stay in log-time order. ``mcap-ros2-support`` and Foxglove decode it;
  Foxglove's Plot panel cannot plot it as a time series, which is what the 50 Hz topics of
  :mod:`blendctl.foxglove` are for.

  Logs written before batching hold one message per step of schema ``blendctl_msgs/msg/Step``
  or ``blendctl_msgs/msg/Step<n>Bo`` (the row type above, the payload the CDR header and one
  row); :func:`read_run` reads both, to the same :class:`RunLog`.
* ``/events``: JSON messages ``{"t_s": ..., "kind": ..., ...}`` (schema encoding
  ``jsonschema``, message encoding ``json``). The last event of a closed log is the outcome,
  of kind ``success``, ``failure``, ``interrupted`` or ``error``, with a ``reason``.
* ``/log``: each event again as a ``foxglove.Log`` (protobuf), for Foxglove's Log panel: a
  level (:data:`LOG_LEVELS`), the kind and data as one line of text, the name ``blendctl``.
* a Metadata record named ``blendctl`` (string to string map) describing the trial.

Stamps inside the messages (``stamp_ns``, an event's ``t_s``) are simulated time,
``round(t_s * 1e9)`` [ns]. A message's log time is that plus the writer's
``log_time_origin_ns``: 0 by default (log time is simulated time), the wall-clock start of the run
for a trial (:func:`~blendctl.executor.run_trial`), so that a viewer shows the date the run was
made; the origin is then recorded in the metadata as :data:`LOG_TIME_ORIGIN_KEY`.
:func:`read_run` works in simulated seconds either way.

:class:`RunLogWriter` is cheap enough to call inside the control loop (rows are buffered in a
preallocated array and handed to MCAP as one message per block: mcap's pure-Python
``add_message`` costs tens of microseconds a call); :func:`read_run` loads a log back into numpy
arrays; :func:`summarize` gives the plain-data overview ``blendctl inspect`` prints.
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

import numpy as np
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from blendctl.errors import LogError
from blendctl.vocabulary import OUTCOMES, EventKind, Outcome

STEP_TOPIC = "/step"
"""Topic of the step messages (batches of steps; one message per step in older logs)."""

EVENTS_TOPIC = "/events"
"""Topic of the JSON event messages."""

STEP_SCHEMA_NAME = "blendctl_msgs/msg/Step"
"""ROS 2 type name of the step row of logs before the layout got its own name (still read)."""

BATCH_SUFFIX = "Batch"
"""Appended to the step row's type name, it names the ``/step`` message: a batch of rows."""

_STEP_SCHEMA_RE = re.compile(r"^blendctl_msgs/msg/Step(?:\d+Bo)?$")
"""ROS 2 type names of step rows: ``Step<n>Bo`` names the layout of a recipe with n BOs."""

_BATCH_SCHEMA_RE = re.compile(r"^blendctl_msgs/msg/Step(?:\d+Bo)?Batch$")
"""ROS 2 type names of the ``/step`` batch messages: a row type's name and :data:`BATCH_SUFFIX`."""

_MSGDEF_SEPARATOR = "=" * 80
"""Line between a ``ros2msg`` definition and each of its dependencies (``MSG: <type>``)."""

LOG_TOPIC = "/log"
"""Topic of the events as ``foxglove.Log`` messages (Foxglove's Log panel)."""

LOG_NAME = "blendctl"
"""The ``name`` (the source) of every ``/log`` message."""

LOG_TIME_ORIGIN_KEY = "log_time_origin_ns"
"""Metadata key of the log time of simulated time 0 [ns since the Unix epoch], when not 0."""

EVENT_SCHEMA_NAME = "blendctl_msgs/Event"
"""Name of the JSON schema of the event messages."""

METADATA_NAME = "blendctl"
"""Name of the MCAP Metadata record holding the trial metadata."""

CDR_HEADER = b"\x00\x01\x00\x00"
"""CDR encapsulation header: plain CDR, little endian, no options."""

DEFAULT_FLUSH_ROWS = 200
"""Step rows buffered before they are handed to MCAP (0.2 s of a 1 kHz loop)."""

CHUNK_SIZE_BYTES = 1024 * 1024
"""Target size of an MCAP chunk before zstd compression, bytes."""

MAX_TIME_S = 1e9
"""Upper bound on simulated times, seconds (MCAP log times are uint64 nanoseconds)."""

_MAX_TIME_NS = round(MAX_TIME_S * 1e9)

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_FIELD_NAME_RE = re.compile(r"^[a-z](?:[a-z0-9]|_(?!_))*(?<!_)$")
_MSGDEF_LINE_RE = re.compile(r"^float32\[(\d+)\]\s+([A-Za-z_][A-Za-z0-9_]*)$")
_EVENT_JSON_SCHEMA = json.dumps(
    {
        "title": EVENT_SCHEMA_NAME,
        "description": "A blendctl run event; t_s is simulated time in seconds.",
        "type": "object",
        "properties": {"t_s": {"type": "number"}, "kind": {"type": "string"}},
        "required": ["t_s", "kind"],
        "additionalProperties": True,
    }
).encode()


LOG_LEVELS: dict[str, str] = {
    EventKind.TRUE_END: "DEBUG",  # the referee's truth, not something the robot knows
    EventKind.RECOVERY: "WARNING",
    EventKind.REFLEX: "WARNING",
    EventKind.DISTURBANCE: "WARNING",
    EventKind.DISTURBANCE_END: "WARNING",
    Outcome.FAILURE: "ERROR",
    Outcome.ERROR: "ERROR",
    Outcome.INTERRUPTED: "WARNING",
}
"""``foxglove.Log`` level name of an event kind on ``/log``; every other kind is ``INFO``."""


def log_text(kind: str, data: Mapping[str, Any]) -> str:
    """An event as the one line of a ``/log`` message: its kind, then ``key=value`` (JSON values)."""
    parts = [
        f"{key}={json.dumps(value, allow_nan=False, separators=(',', ':'))}" for key, value in data.items()
    ]
    return " ".join([kind, *parts])


class _LogMessages:
    """Encodes the ``/log`` messages: one ``foxglove.Log`` protobuf class, imported once per writer."""

    def __init__(self) -> None:
        from foxglove_schemas_protobuf.Log_pb2 import Log
        from mcap_protobuf.schema import build_file_descriptor_set

        self._log = Log
        self.schema = build_file_descriptor_set(Log).SerializeToString()

    def encode(self, t_ns: int, kind: str, data: Mapping[str, Any]) -> bytes:
        """The ``foxglove.Log`` of one event at log time ``t_ns``."""
        msg = self._log(level=self._log.Level.Value(LOG_LEVELS.get(kind, "INFO")), name=LOG_NAME)
        msg.message = log_text(kind, data)
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(t_ns, 1_000_000_000)
        return msg.SerializeToString()


@dataclass(frozen=True, slots=True)
class Event:
    """One ``/events`` message of the run log: its kind and data (the time is the step's)."""

    kind: str
    """Its kind (:class:`~blendctl.vocabulary.EventKind`)."""
    data: dict[str, Any]
    """Its data: JSON values."""


def json_safe(value: Any) -> Any:
    """Return ``value`` as plain JSON data.

    numpy scalars and arrays become Python numbers and (nested) lists, tuples and sets become
    lists, mapping keys become strings, NaN and +/-inf become ``None`` (JSON ``null``), and
    :class:`~pathlib.Path` becomes a string. Anything else is logged as its ``repr`` rather
    than failing the run that logs it.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def _time_ns(t_s: float, what: str) -> int:
    """Convert a simulated time in seconds to an MCAP log time in nanoseconds."""
    t = float(t_s)
    if not 0.0 <= t < MAX_TIME_S:
        raise ValueError(f"{what}: time must be finite and in [0, {MAX_TIME_S:g}) s, got {t!r}")
    return round(t * 1e9)


def step_msgdef(fields: Mapping[str, int]) -> str:
    """ROS 2 message definition of the step row: one ``float32[n] name`` line per field."""
    return "".join(f"float32[{n}] {name}\n" for name, n in fields.items())


def step_batch_msgdef(fields: Mapping[str, int], step_schema_name: str = STEP_SCHEMA_NAME) -> str:
    """ROS 2 message definition of the ``/step`` batch message, with its row type.

    Args:
        fields: The row's field name to length, in row order.
        step_schema_name: The row type's name, ``blendctl_msgs/msg/Step[<n>Bo]``; the batch
            is ``<that>Batch`` and refers to the row as ``blendctl_msgs/Step[<n>Bo]``.
    """
    row_type = _row_type(step_schema_name)
    return (
        "# Control steps written together: steps[i] is the step at stamp_ns[i], simulated time [ns].\n"
        "uint64[] stamp_ns\n"
        f"{row_type}[] steps\n"
        f"{_MSGDEF_SEPARATOR}\nMSG: {row_type}\n{step_msgdef(fields)}"
    )


def _row_type(step_schema_name: str) -> str:
    """``blendctl_msgs/msg/Step5Bo`` as a field type of ``ros2msg``: ``blendctl_msgs/Step5Bo``."""
    return step_schema_name.replace("/msg/", "/", 1)


class RunLogWriter:
    """Write one trial's run log to an MCAP file.

    Args:
        path: Output file; its parent directory is created. An existing file is replaced.
        metadata: Trial description, string to string, stored as the ``blendctl`` Metadata
            record.
        fields: Step field name to length (number of float32 values), in row order, e.g.
            ``{"pqm": 32, "wrench_cmd": 6, "q": 7}``. Names must be ROS 2 field names
            (lower case letters, digits, single underscores, starting with a letter).
        flush_rows: Step rows buffered before they are written to MCAP, as one message.
        step_schema_name: ROS 2 type name of the step row, ``blendctl_msgs/msg/Step[<n>Bo]``;
            one name per field layout, so that a viewer never meets two definitions under one
            name. The ``/step`` schema is the batch of such rows, ``<step_schema_name>Batch``.
        log_time_origin_ns: Log time of simulated time 0 [ns since the Unix epoch]; every message's
            log time is it plus its simulated time. 0: log time is simulated time. Otherwise it is
            recorded in the metadata as :data:`LOG_TIME_ORIGIN_KEY`.

    More channels (Foxglove's topics, :mod:`blendctl.foxglove`) are added with
    :meth:`add_channel` and written with :meth:`message`; :meth:`attach` stores a file.

    Use as a context manager so an exception still leaves a valid, closed file::

        with RunLogWriter(path, meta, {"q": 7, "wrench_cmd": 6}) as log:
            for k in range(n):
                log.step(k * 1e-3, row)
            log.close("success", "all BOs done")

    Raises:
        ValueError: ``fields`` is empty or has an invalid name or length.
        TypeError: a metadata key or value is not a string.
        OSError: the file cannot be created.
    """

    def __init__(
        self,
        path: Path,
        metadata: dict[str, str],
        fields: dict[str, int],
        flush_rows: int = DEFAULT_FLUSH_ROWS,
        step_schema_name: str = STEP_SCHEMA_NAME,
        log_time_origin_ns: int = 0,
    ) -> None:
        if not _STEP_SCHEMA_RE.match(step_schema_name):
            raise ValueError(f"step schema name {step_schema_name!r} is not blendctl_msgs/msg/Step[<n>Bo]")
        if not fields:
            raise ValueError("run log needs at least one step field")
        for name, n in fields.items():
            if not isinstance(name, str) or not _FIELD_NAME_RE.match(name):
                raise ValueError(
                    f"step field name {name!r} is not a ROS 2 field name "
                    "(lower case letters, digits, single underscores, starting with a letter)"
                )
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"step field {name!r}: length must be an int >= 1, got {n!r}")
        for key, val in metadata.items():
            if not isinstance(key, str) or not isinstance(val, str):
                raise TypeError(f"run log metadata must map str to str, got {key!r}: {val!r}")
        if int(flush_rows) < 1:
            raise ValueError(f"flush_rows must be >= 1, got {flush_rows!r}")
        origin = int(log_time_origin_ns)
        if not 0 <= origin < 2**64 - _MAX_TIME_NS:
            raise ValueError(f"log_time_origin_ns must be in [0, 2**64 - {_MAX_TIME_NS}), got {origin!r}")
        metadata = dict(metadata)
        if origin:
            if LOG_TIME_ORIGIN_KEY in metadata:
                raise ValueError(f"metadata may not hold {LOG_TIME_ORIGIN_KEY!r}: the writer records it")
            metadata[LOG_TIME_ORIGIN_KEY] = str(origin)

        self.path = Path(path)
        self.fields: dict[str, int] = {name: int(n) for name, n in fields.items()}
        self.width = sum(self.fields.values())
        """Values per step row (sum of the field lengths)."""
        self._row_shape = (self.width,)
        self._cap = int(flush_rows)
        self._rows = np.empty((self._cap, self.width), dtype=np.float32)
        self._times_s = np.empty(self._cap, dtype=np.float64)
        self._n = 0
        self._n_steps = 0
        self._last_t_s = 0.0
        self._closed = False
        self.log_time_origin_ns = origin
        """Log time of simulated time 0 [ns]: a message's log time is it plus its simulated time."""
        self._log_messages = _LogMessages()

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        try:
            self._writer = Writer(self._file, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
            self._writer.start(profile="", library="blendctl.runlog")
            self._writer.add_metadata(METADATA_NAME, dict(metadata))
            step_schema = self._writer.register_schema(
                step_schema_name + BATCH_SUFFIX,
                "ros2msg",
                step_batch_msgdef(self.fields, step_schema_name).encode(),
            )
            self._step_channel = self._writer.register_channel(STEP_TOPIC, "cdr", step_schema)
            event_schema = self._writer.register_schema(EVENT_SCHEMA_NAME, "jsonschema", _EVENT_JSON_SCHEMA)
            self._event_channel = self._writer.register_channel(EVENTS_TOPIC, "json", event_schema)
            log_schema = self._writer.register_schema("foxglove.Log", "protobuf", self._log_messages.schema)
            self._log_channel = self._writer.register_channel(LOG_TOPIC, "protobuf", log_schema)
        except BaseException:
            self._closed = True
            self._file.close()
            raise

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has finished the file."""
        return self._closed

    @property
    def n_steps(self) -> int:
        """Step rows logged so far (buffered ones included)."""
        return self._n_steps + self._n

    @property
    def bytes_written(self) -> int:
        """Bytes of the file so far (what the MCAP writer has handed on; its open chunk not yet)."""
        return self._file.tell()

    def add_channel(
        self, topic: str, schema_name: str, schema_encoding: str, schema: str | bytes, message_encoding: str
    ) -> int:
        """Register a further topic with its schema; the channel id for :meth:`message`."""
        data = schema.encode() if isinstance(schema, str) else schema
        schema_id = self._writer.register_schema(schema_name, schema_encoding, data)
        return self._writer.register_channel(topic, message_encoding, schema_id)

    def message(self, channel: int, t_s: float, data: bytes) -> None:
        """Write one encoded message on a channel of :meth:`add_channel` at simulated time ``t_s`` [s]."""
        self.message_ns(channel, self.log_time_origin_ns + _time_ns(t_s, "message"), data)

    def message_ns(self, channel: int, t_ns: int, data: bytes) -> None:
        """:meth:`message` at a log time in nanoseconds, :attr:`log_time_origin_ns` included (the
        caller checked it).

        Buffered step rows are not flushed first: in the file such a message may precede the batch
        of steps of earlier log times (MCAP readers order by the chunk's message index;
        ``read_run`` reads ``/step`` and ``/events`` only, which stay in order).
        """
        if self._closed:
            raise RuntimeError(f"{self.path}: message() on a closed run log")
        self._writer.add_message(channel, t_ns, data, t_ns)

    def attach(self, name: str, media_type: str, data: bytes) -> None:
        """Store a file (e.g. the URDF) as an MCAP attachment, at the log time of simulated time 0."""
        t_ns = self.log_time_origin_ns
        self._writer.add_attachment(t_ns, t_ns, name, media_type, data)

    def step(self, t_s: float, row: np.ndarray) -> None:
        """Log one control step.

        Args:
            t_s: Simulated time of the step, seconds (>= 0).
            row: 1-D array of ``width`` values, the fields concatenated in order; cast to
                float32. Copied, so the caller may reuse it.

        Raises:
            ValueError: ``row`` has the wrong shape, or ``t_s`` is negative or not finite.
            RuntimeError: the writer is closed.
        """
        # One branch on the hot path; NaN fails the chained comparison too.
        if self._closed or row.shape != self._row_shape or not 0.0 <= t_s < MAX_TIME_S:
            self._reject_step(t_s, row)
        n = self._n
        self._rows[n] = row
        self._times_s[n] = t_s
        n += 1
        self._n = n
        if n == self._cap:
            self._flush_steps()

    def _reject_step(self, t_s: float, row: np.ndarray) -> None:
        """Raise the error for a step() call that failed the hot-path check."""
        if self._closed:
            raise RuntimeError(f"{self.path}: step() on a closed run log")
        if row.shape != self._row_shape:
            raise ValueError(f"step row must have shape {self._row_shape}, got {row.shape}")
        raise ValueError(f"step time must be finite and in [0, {MAX_TIME_S:g}) s, got {t_s!r}")

    def _flush_steps(self) -> None:
        """Hand the buffered step rows to MCAP as one batch message (none if no row is buffered)."""
        n = self._n
        if n == 0:
            return
        times_s = self._times_s[:n]
        stamps_ns = np.rint(times_s * 1e9).astype("<u8")
        count = struct.pack("<I", n)
        payload = b"".join(
            (
                CDR_HEADER,
                count,
                b"\x00\x00\x00\x00",  # uint64 stamps align to 8 from the end of the header
                stamps_ns.tobytes(),
                count,
                self._rows[:n].astype("<f4", copy=False).tobytes(),
            )
        )
        t_ns = self.log_time_origin_ns + int(stamps_ns[0])
        self._writer.add_message(self._step_channel, t_ns, payload, t_ns, self._n_steps & 0xFFFFFFFF)
        self._n_steps += n
        self._last_t_s = max(self._last_t_s, float(times_s.max()))
        self._n = 0

    def event(self, t_s: float, kind: str, **data: Any) -> None:
        """Log an event ``{"t_s": t_s, "kind": kind, **data}`` on ``/events``, and on ``/log``.

        Pending step rows are written first, so steps and events stay in time order. Values are
        made JSON-safe with :func:`json_safe` (numpy to lists and numbers, NaN/inf to null).

        Args:
            t_s: Simulated time of the event, seconds (>= 0).
            kind: What happened, e.g. ``"bo_start"``, ``"contact"``.
            **data: Further JSON-able payload.

        Raises:
            ValueError: ``t_s`` is negative or not finite.
            RuntimeError: the writer is closed.
        """
        if self._closed:
            raise RuntimeError(f"{self.path}: event() on a closed run log")
        self._write_event(t_s, kind, data)

    def _write_event(self, t_s: float, kind: str, data: Mapping[str, Any]) -> None:
        """Flush pending steps, then write one event message (``/events`` and ``/log``)."""
        t_ns = self.log_time_origin_ns + _time_ns(t_s, f"event {kind!r}")
        self._flush_steps()
        payload = {"t_s": float(t_s), "kind": str(kind), **json_safe(dict(data))}
        payload["t_s"], payload["kind"] = float(t_s), str(kind)  # data cannot override them
        raw = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        self._writer.add_message(self._event_channel, t_ns, raw, t_ns)
        shown = {k: v for k, v in payload.items() if k != "kind"}  # t_s first: the simulated time
        self._writer.add_message(
            self._log_channel, t_ns, self._log_messages.encode(t_ns, str(kind), shown), t_ns
        )
        self._last_t_s = max(self._last_t_s, float(t_s))

    def close(self, outcome: str, reason: str, *, t_s: float | None = None, **data: Any) -> None:
        """Write the outcome event and finish the file (summary and footer). Idempotent.

        Args:
            outcome: One of :data:`OUTCOMES`.
            reason: One line on why the run ended so.
            t_s: Time of the outcome event, seconds; defaults to the latest time logged.
            **data: Further payload of the outcome event.

        Raises:
            ValueError: ``outcome`` is not one of :data:`OUTCOMES` (nothing is written then).
        """
        if self._closed:
            return
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        if t_s is not None:
            _time_ns(t_s, f"close({outcome!r})")
        try:
            self._flush_steps()  # first, so that the default time is the latest step's
            when = self._last_t_s if t_s is None else t_s
            self._write_event(when, outcome, {"reason": str(reason), **data})
            self._writer.finish()
        finally:
            self._closed = True
            self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._closed:
            return
        if exc is None:
            self.close(Outcome.ERROR, "writer closed without an outcome")
        elif isinstance(exc, KeyboardInterrupt):
            self.close(Outcome.INTERRUPTED, "KeyboardInterrupt")
        else:
            self.close(Outcome.ERROR, repr(exc))


@dataclass(frozen=True)
class RunLog:
    """One trial's run log, loaded.

    Attributes:
        metadata: The ``blendctl`` Metadata record (empty if the file has none).
        events: Event payloads in log order, each with at least ``t_s`` and ``kind``.
        t_s: (N,) float64 step times, seconds.
        fields: Field name to (N, n) float32 array of that field's values per step.
        field_names: Field names in row order (the schema's order).
        path: File it was read from.
        truncated: The file had no valid end (the writer never closed it); only the complete
            chunks before the damage were read.
    """

    metadata: dict[str, str]
    events: list[dict[str, Any]]
    t_s: np.ndarray
    fields: dict[str, np.ndarray]
    field_names: tuple[str, ...]
    path: Path | None = None
    truncated: bool = False

    @property
    def n_steps(self) -> int:
        """Number of step records."""
        return int(self.t_s.shape[0])

    @property
    def log_time_origin_ns(self) -> int:
        """Log time of simulated time 0 [ns since the Unix epoch]: 0 where log time is simulated time."""
        return int(self.metadata.get(LOG_TIME_ORIGIN_KEY, "0"))

    @property
    def outcome(self) -> dict[str, Any] | None:
        """The last event if it is an outcome (kind in :data:`OUTCOMES`), else ``None``."""
        if self.events and self.events[-1].get("kind") in OUTCOMES:
            return self.events[-1]
        return None

    def row(self, i: int) -> np.ndarray:
        """Step ``i`` as one concatenated float32 row, as it was passed to ``step()``."""
        return np.concatenate([self.fields[name][i] for name in self.field_names])


def parse_step_msgdef(text: str) -> dict[str, int]:
    """Field layout of a step row's message definition (``blendctl_msgs/msg/Step[<n>Bo]``).

    Args:
        text: The ``ros2msg`` schema text, one ``float32[n] name`` line per field; blank
            lines and ``#`` comments are ignored.

    Returns:
        Field name to length, in definition order.

    Raises:
        ValueError: a line is not a fixed-size float32 array field, or a name repeats.
    """
    layout: dict[str, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _MSGDEF_LINE_RE.match(line)
        if m is None:
            raise ValueError(f"msgdef line {lineno}: expected 'float32[n] name', got {raw.strip()!r}")
        n, name = int(m.group(1)), m.group(2)
        if n < 1 or name in layout:
            raise ValueError(f"msgdef line {lineno}: bad or repeated field {raw.strip()!r}")
        layout[name] = n
    if not layout:
        raise ValueError("msgdef has no fields")
    return layout


def parse_step_batch_msgdef(text: str) -> dict[str, int]:
    """Field layout of a ``/step`` batch message definition (:func:`step_batch_msgdef`).

    Args:
        text: The ``ros2msg`` schema text: ``uint64[] stamp_ns`` and ``<row type>[] steps``
            (comments and blank lines ignored), then the row type's definition after a
            separator line and ``MSG: <row type>``.

    Returns:
        The row's field name to length, in definition order.

    Raises:
        ValueError: the text is not of that form, or the row type's definition is not one
            :func:`parse_step_msgdef` reads.
    """
    main, *deps = re.split(r"^={3,}[ \t]*$\n?", text, flags=re.MULTILINE)
    lines = [raw.split("#", 1)[0].split() for raw in main.splitlines()]
    lines = [words for words in lines if words]
    if len(lines) != 2 or lines[0] != ["uint64[]", "stamp_ns"] or lines[1][1:] != ["steps"]:
        raise ValueError("batch msgdef: expected the fields 'uint64[] stamp_ns' and '<row type>[] steps'")
    row_type = lines[1][0].removesuffix("[]")
    if row_type == lines[1][0]:
        raise ValueError(f"batch msgdef: 'steps' must be an unbounded sequence, got {lines[1][0]!r}")
    for dep in deps:
        head, _, body = dep.lstrip("\n").partition("\n")
        if head.strip() == f"MSG: {row_type}":
            return parse_step_msgdef(body)
    raise ValueError(f"batch msgdef: no definition of the row type {row_type!r}")


def read_run(path: str | Path, *, allow_truncated: bool = False) -> RunLog:
    """Load a run log written by :class:`RunLogWriter`, batched or one message per step.

    Args:
        path: The MCAP file.
        allow_truncated: Return what is readable from a file without a valid end (a crashed
            or killed run: the steps and events of its complete chunks) with
            ``truncated=True``, instead of raising.

    Returns:
        The log; files written and closed by :class:`RunLogWriter` read back exactly, and the
        same steps logged one message per step (logs before batching) read back the same.

    Raises:
        LogError: the file is missing or unreadable, not MCAP, truncated or corrupt (unless
            ``allow_truncated``), has no ``blendctl_msgs/msg/Step...`` channel on ``/step``, or
            holds a malformed step or event message.
    """
    p = Path(path)
    try:
        fh = open(p, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise LogError(f"{p}: run log not found") from None
    except IsADirectoryError:
        raise LogError(f"{p}: is a directory, not a run log") from None
    except OSError as e:
        raise LogError(f"{p}: cannot open run log ({e.strerror or e})") from None
    with fh:
        return _read_stream(p, fh, allow_truncated)


def _read_stream(p: Path, fh: IO[bytes], allow_truncated: bool) -> RunLog:
    """Body of :func:`read_run` on an open binary file."""
    try:
        magic = fh.read(len(_MCAP_MAGIC))
        size_bytes = fh.seek(0, 2)
        fh.seek(0)
    except OSError as e:
        raise LogError(f"{p}: cannot read run log ({e.strerror or e})") from None
    if not magic:
        raise LogError(f"{p}: empty file, not an MCAP run log")
    if magic != _MCAP_MAGIC:
        raise LogError(f"{p}: not an MCAP file (bad magic bytes)")

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, str] | None = None
    messages: list[Message] = []
    footer_seen = False
    damage: str | None = None
    reader = StreamReader(fh, validate_crcs=True, record_size_limit=size_bytes)
    try:
        for record in reader.records:
            if isinstance(record, Message):
                messages.append(record)
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Metadata):
                if record.name == METADATA_NAME and metadata is None:
                    metadata = dict(record.metadata)
            elif isinstance(record, Footer):
                footer_seen = True
    except Exception as e:  # mcap, struct, zstd, unicode...: all mean the bytes are damaged
        if isinstance(e, (EndOfFile, struct.error)):
            damage = f"file ends mid-record after {size_bytes} bytes"
        else:
            damage = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    truncated = damage is not None

    step_channel = _find_step_channel(p, schemas, channels, damage)
    step_schema = schemas[step_channel.schema_id]
    batched = _BATCH_SCHEMA_RE.match(step_schema.name) is not None
    layout = _parse_layout(p, step_schema, batched)
    event_ids = {c.id for c in channels.values() if c.topic == EVENTS_TOPIC and c.message_encoding == "json"}

    step_messages: list[Message] = []
    events: list[dict[str, Any]] = []
    for msg in messages:
        if msg.channel_id == step_channel.id:
            step_messages.append(msg)
        elif msg.channel_id in event_ids:
            events.append(_decode_event(p, msg))

    decode = _decode_batches if batched else _decode_steps
    t_s, fields = decode(p, layout, step_messages)
    if truncated and not allow_truncated:
        where = "after the footer" if footer_seen else "no valid end"
        raise LogError(
            f"{p}: truncated or corrupt MCAP ({where}; {damage}); {t_s.shape[0]} steps and "
            f"{len(events)} events are readable (blendctl inspect --allow-truncated shows them)"
        )
    return RunLog(
        metadata=metadata if metadata is not None else {},
        events=events,
        t_s=t_s,
        fields=fields,
        field_names=tuple(layout),
        path=p,
        truncated=truncated,
    )


def read_outcome(path: str | Path) -> dict[str, Any]:
    """The outcome event of a closed run log, read from its index: the file's summary and the last
    ``/events`` message only, not its steps (milliseconds for a log of any length).

    Raises:
        LogError: The file is missing, not MCAP, was never closed (no summary: truncated, a killed
            run), is damaged where the events are, or its last event is no outcome.
    """
    from mcap.reader import SeekingReader

    p = Path(path)
    try:
        with open(p, "rb") as fh:
            if fh.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
                raise LogError(f"{p}: not an MCAP file (bad magic bytes)")
            fh.seek(0)
            reader = SeekingReader(fh, validate_crcs=True)
            if reader.get_summary() is None:
                raise LogError(f"{p}: no summary (the log was never closed: truncated or killed)")
            last = next(iter(reader.iter_messages(topics=[EVENTS_TOPIC], reverse=True)), None)
    except LogError:
        raise
    except FileNotFoundError:
        raise LogError(f"{p}: run log not found") from None
    except Exception as exc:  # mcap, struct, zstd, OSError: all mean the file is damaged or unreadable
        raise LogError(f"{p}: truncated or corrupt MCAP ({type(exc).__name__}: {exc})") from None
    if last is None:
        raise LogError(f"{p}: no events, so no outcome")
    event = _decode_event(p, last[2])
    if event["kind"] not in OUTCOMES:
        raise LogError(f"{p}: the last event is {event['kind']!r}, not an outcome ({', '.join(OUTCOMES)})")
    return event


def _is_step_schema(schema: Schema) -> bool:
    """Whether ``schema`` is a blendctl step message: a batch of rows, or one row (older logs)."""
    name = schema.name
    return schema.encoding == "ros2msg" and bool(_BATCH_SCHEMA_RE.match(name) or _STEP_SCHEMA_RE.match(name))


def _find_step_channel(
    p: Path, schemas: dict[int, Schema], channels: dict[int, Channel], damage: str | None
) -> Channel:
    """The ``/step`` channel whose schema is the blendctl step message (batched or per step).

    ``damage`` describes where reading the file stopped early, ``None`` if it read to the end.
    """
    found = [
        c
        for c in channels.values()
        if c.topic == STEP_TOPIC
        and c.message_encoding == "cdr"
        and c.schema_id in schemas
        and _is_step_schema(schemas[c.schema_id])
    ]
    wanted = f"{STEP_SCHEMA_NAME}[<n>Bo][{BATCH_SUFFIX}]"
    if not found:
        if damage is not None:
            raise LogError(f"{p}: truncated or corrupt MCAP before the {wanted} schema ({damage})")
        raise LogError(f"{p}: not a blendctl run log (no {STEP_TOPIC!r} channel of ROS 2 schema {wanted})")
    if len(found) > 1:
        raise LogError(f"{p}: {len(found)} {STEP_TOPIC!r} channels of {wanted}, expected one")
    return found[0]


def _parse_layout(p: Path, schema: Schema, batched: bool) -> dict[str, int]:
    """Field layout from the step schema record of file ``p``, as a :class:`LogError` if bad."""
    try:
        text = schema.data.decode("utf-8")
        return parse_step_batch_msgdef(text) if batched else parse_step_msgdef(text)
    except (UnicodeDecodeError, ValueError) as e:
        raise LogError(f"{p}: unsupported {schema.name} schema: {e}") from None


def _decode_event(p: Path, msg: Message) -> dict[str, Any]:
    """One ``/events`` JSON payload, checked to be an object with ``t_s`` and ``kind``."""
    try:
        ev = json.loads(msg.data)
    except (UnicodeDecodeError, ValueError) as e:
        raise LogError(f"{p}: malformed event at log time {msg.log_time} ns: {e}") from None
    if not isinstance(ev, dict) or "kind" not in ev or "t_s" not in ev:
        raise LogError(f"{p}: event at log time {msg.log_time} ns lacks 't_s' or 'kind'")
    t_s, kind = ev["t_s"], ev["kind"]
    if not isinstance(kind, str) or isinstance(t_s, bool) or not isinstance(t_s, (int, float)):
        raise LogError(f"{p}: event at log time {msg.log_time} ns: 't_s' must be a number, 'kind' text")
    return ev


def _decode_batches(
    p: Path, layout: dict[str, int], messages: list[Message]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-field (N, n) float32 arrays and (N,) times [s] of the ``/step`` batch messages."""
    width = sum(layout.values())
    stamps: list[np.ndarray] = []
    rows: list[np.ndarray] = []
    for i, msg in enumerate(messages):
        data = msg.data
        n = struct.unpack_from("<I", data, 4)[0] if len(data) >= 8 else -1
        at = 8 + (4 if n > 0 else 0)  # uint64 stamps align to 8 from the end of the CDR header
        size = at + 8 * n + 4 + 4 * width * n
        if (
            data[:4] != CDR_HEADER
            or n < 0
            or len(data) != size
            or data[at + 8 * n : at + 8 * n + 4] != data[4:8]
        ):
            raise LogError(
                f"{p}: step batch {i} (log time {msg.log_time} ns) is malformed: {len(data)} bytes, not "
                f"the CDR header, n stamps (uint64) and n rows of {width} float32"
            )
        stamps.append(np.frombuffer(data, dtype="<u8", count=n, offset=at))
        rows.append(np.frombuffer(data, dtype="<f4", count=n * width, offset=at + 8 * n + 4))
    t_ns = np.concatenate(stamps) if stamps else np.empty(0, dtype="<u8")
    values = np.concatenate(rows).reshape(-1, width) if rows else np.empty((0, width), dtype="<f4")
    return t_ns.astype(np.int64).astype(np.float64) / 1e9, _split_fields(layout, values)


def _decode_steps(
    p: Path, layout: dict[str, int], messages: list[Message]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-field (N, n) float32 arrays and (N,) times [s] of one-row step messages (older logs)."""
    width = sum(layout.values())
    size = 4 + 4 * width
    n = len(messages)
    bad = next((i for i, m in enumerate(messages) if len(m.data) != size), None)
    if bad is not None:
        raise LogError(
            f"{p}: step {bad} has {len(messages[bad].data)} bytes, the schema needs {size} "
            f"(CDR header + {width} float32)"
        )
    packed = np.frombuffer(b"".join(m.data for m in messages), dtype=np.uint8).reshape(n, size)
    if n and not np.array_equal(packed[:, :4], np.broadcast_to(np.frombuffer(CDR_HEADER, np.uint8), (n, 4))):
        raise LogError(f"{p}: step payload without the little-endian CDR header 00 01 00 00")
    values = np.ascontiguousarray(packed[:, 4:]).view("<f4")
    t_s = np.asarray([m.log_time for m in messages], dtype=np.int64).astype(np.float64) / 1e9
    return t_s, _split_fields(layout, values)


def _split_fields(layout: dict[str, int], values: np.ndarray) -> dict[str, np.ndarray]:
    """The (N, width) little-endian float32 rows as one (N, n) float32 array per field."""
    values = values.astype(np.float32, copy=False)
    fields: dict[str, np.ndarray] = {}
    col = 0
    for name, k in layout.items():
        fields[name] = values[:, col : col + k].copy()
        col += k
    return fields


def summarize(run: RunLog) -> dict[str, Any]:
    """Plain-data (JSON-able) overview of a run, for ``blendctl inspect``.

    Returns:
        ``path``, ``n_steps``, ``t_start_s``, ``t_end_s``, ``duration_s`` (last minus first
        step time, seconds; 0 without steps), ``fields`` (name to length, in order),
        ``outcome`` and ``reason`` (``None`` without an outcome event), ``n_events``,
        ``events`` (``{"kind", "t_s"}`` each), ``metadata_keys`` and ``truncated``.
    """
    n = run.n_steps
    t0 = float(run.t_s[0]) if n else None
    t1 = float(run.t_s[-1]) if n else None
    out = run.outcome
    sizes = {name: int(run.fields[name].shape[1]) for name in run.field_names}
    return {
        "path": str(run.path) if run.path is not None else None,
        "n_steps": n,
        "t_start_s": t0,
        "t_end_s": t1,
        "duration_s": (t1 - t0) if t0 is not None and t1 is not None else 0.0,
        "fields": sizes,
        "outcome": out["kind"] if out else None,
        "reason": out.get("reason") if out else None,
        "n_events": len(run.events),
        "events": [{"kind": ev.get("kind"), "t_s": ev.get("t_s")} for ev in run.events],
        "metadata_keys": list(run.metadata),
        "truncated": run.truncated,
    }
