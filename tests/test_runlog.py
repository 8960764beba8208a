"""Tests of blendctl.runlog: MCAP run logs written by RunLogWriter and read by read_run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders

from blendctl.errors import LogError
from blendctl.runlog import (
    CDR_HEADER,
    DEFAULT_FLUSH_ROWS,
    LOG_NAME,
    LOG_TIME_ORIGIN_KEY,
    LOG_TOPIC,
    STEP_SCHEMA_NAME,
    RunLog,
    RunLogWriter,
    json_safe,
    log_text,
    parse_step_batch_msgdef,
    parse_step_msgdef,
    read_run,
    step_batch_msgdef,
    step_msgdef,
    summarize,
)

FIELDS = {"pqm": 4, "wrench_cmd": 6, "q": 3}
WIDTH = sum(FIELDS.values())
META = {"recipe": "plug_a.yaml", "seed": "7", "position": "A"}
DT_S = 1e-3


def _rows(n: int, width: int = WIDTH, seed: int = 0) -> np.ndarray:
    """(n, width) float32 rows with awkward values (denormals, extremes, inf, NaN) mixed in."""
    rows = np.random.default_rng(seed).standard_normal((n, width)).astype(np.float32)
    specials = np.array([np.nan, np.inf, -np.inf, 1e-45, -0.0, 3.4e38], dtype=np.float32)
    rows.flat[: specials.size * 7 : 7] = specials
    return rows


def _write(path: Path, rows: np.ndarray, fields: dict[str, int] = FIELDS) -> None:
    """Log ``rows`` at 1 kHz starting at t = 1 ms and close with success."""
    with RunLogWriter(path, META, fields) as log:
        for k, row in enumerate(rows):
            log.step((k + 1) * DT_S, row)
        log.close("success", "all BOs done")


def _write_per_step(
    path: Path,
    rows: np.ndarray,
    fields: dict[str, int] = FIELDS,
    schema_name: str = "blendctl_msgs/msg/Step3Bo",
    events: dict[int, str] | None = None,
) -> None:
    """Log ``rows`` as logs before batching did: one CDR message per step, with mcap's Writer.

    ``events`` maps a step index to the kind of an event logged at its time, after it; the
    outcome ``success`` follows the last step.
    """
    events = events or {}
    with path.open("wb") as f:
        w = Writer(f, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="", library="blendctl.runlog")
        w.add_metadata("blendctl", dict(META))
        sid = w.register_schema(schema_name, "ros2msg", step_msgdef(fields).encode())
        step = w.register_channel("/step", "cdr", sid)
        eid = w.register_schema("blendctl_msgs/Event", "jsonschema", b"{}")
        event = w.register_channel("/events", "json", eid)
        t_ns = 0
        for k, row in enumerate(rows):
            t_s = (k + 1) * DT_S
            t_ns = round(t_s * 1e9)
            w.add_message(step, t_ns, CDR_HEADER + row.astype("<f4").tobytes(), t_ns, k)
            if k in events:
                w.add_message(event, t_ns, json.dumps({"t_s": t_s, "kind": events[k]}).encode(), t_ns)
        outcome = {"t_s": len(rows) * DT_S, "kind": "success", "reason": "done"}
        w.add_message(event, t_ns, json.dumps(outcome).encode(), t_ns)
        w.finish()


def _step_messages(path: Path) -> list[Message]:
    """The ``/step`` messages of a log, in file order."""
    with path.open("rb") as f:
        return [msg for _, _, msg in make_reader(f).iter_messages(topics=["/step"], log_time_order=False)]


def _batch_rows(data: bytes) -> int:
    """Rows in a ``/step`` batch payload: the uint32 after the CDR header."""
    return int.from_bytes(data[4:8], "little")


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Bitwise equality of float32 arrays (NaN included)."""
    return a.shape == b.shape and np.array_equal(a.view(np.uint32), b.view(np.uint32))


def test_round_trip_steps_exact(tmp_path: Path) -> None:
    rows = _rows(457)  # not a multiple of the flush block
    path = tmp_path / "deep" / "dir" / "run.mcap"  # parent dirs are created
    _write(path, rows)
    run = read_run(path)
    assert isinstance(run, RunLog)
    assert run.field_names == ("pqm", "wrench_cmd", "q")
    assert run.n_steps == 457 and not run.truncated
    assert run.t_s.dtype == np.float64
    np.testing.assert_allclose(run.t_s, (np.arange(457) + 1) * DT_S, rtol=0, atol=1e-12)
    col = 0
    for name, n in FIELDS.items():
        assert run.fields[name].dtype == np.float32
        assert _same_bits(run.fields[name], rows[:, col : col + n])
        col += n
    assert _same_bits(run.row(5), rows[5])
    assert run.metadata == META


def test_file_is_foxglove_ros2_cdr(tmp_path: Path) -> None:
    ros2 = pytest.importorskip("mcap_ros2.decoder")  # mcap-ros2-support: dev-only dependency
    rows = _rows(230)  # a full batch and a short one
    path = tmp_path / "run.mcap"
    _write(path, rows)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[ros2.DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None  # footer + summary written
        schemas = {s.name: s for s in summary.schemas.values()}
        step = schemas[STEP_SCHEMA_NAME + "Batch"]
        assert step.encoding == "ros2msg"
        assert step.data.decode().endswith(
            "uint64[] stamp_ns\nblendctl_msgs/Step[] steps\n" + "=" * 80 + "\nMSG: blendctl_msgs/Step\n"
            "float32[4] pqm\nfloat32[6] wrench_cmd\nfloat32[3] q\n"
        )
        channels = {c.topic: c for c in summary.channels.values()}
        assert channels["/step"].message_encoding == "cdr"
        assert channels["/events"].message_encoding == "json"
        assert summary.schemas[channels["/events"].schema_id].encoding == "jsonschema"
        decoded = list(reader.iter_decoded_messages(topics=["/step"]))
    assert len(decoded) == 2
    start = 0
    for _, _, msg, batch in decoded:  # the standard decoder gets the numbers the rows had
        n = len(batch.steps)
        assert len(batch.stamp_ns) == n and msg.data[:4] == CDR_HEADER
        assert msg.log_time == batch.stamp_ns[0] and msg.sequence == start  # the first step's
        assert list(batch.stamp_ns) == [round((k + 1) * DT_S * 1e9) for k in range(start, start + n)]
        for name, cols in (("pqm", slice(0, 4)), ("wrench_cmd", slice(4, 10)), ("q", slice(10, 13))):
            got = np.array([getattr(s, name) for s in batch.steps], dtype=np.float32)
            assert _same_bits(got, rows[start : start + n, cols]), name
        start += n
    assert start == 230


def test_a_flush_writes_one_batch_message(tmp_path: Path) -> None:
    rows = _rows(2 * DEFAULT_FLUSH_ROWS + 57)
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, META, FIELDS) as log:
        for k, row in enumerate(rows):
            log.step((k + 1) * DT_S, row)
            if k == 9:  # an event flushes the 10 rows before it
                log.event((k + 1) * DT_S, "bo_start")
        log.close("success", "done")
    msgs = _step_messages(path)
    sizes = [_batch_rows(m.data) for m in msgs]
    assert sizes == [10, DEFAULT_FLUSH_ROWS, DEFAULT_FLUSH_ROWS, len(rows) - 10 - 2 * DEFAULT_FLUSH_ROWS]
    assert [m.sequence for m in msgs] == [0, 10, 10 + DEFAULT_FLUSH_ROWS, 10 + 2 * DEFAULT_FLUSH_ROWS]
    assert [m.log_time for m in msgs] == [round((s + 1) * DT_S * 1e9) for s in (0, 10, 210, 410)]
    run = read_run(path)
    assert run.n_steps == len(rows) and _same_bits(np.stack([run.row(k) for k in range(len(rows))]), rows)


def test_events_order_content_and_interleaving(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    rows = _rows(600)
    with RunLogWriter(path, META, FIELDS) as log:
        for k, row in enumerate(rows):
            t = (k + 1) * DT_S
            log.step(t, row)
            if k in (10, 250, 251):
                log.event(t, "bo_start", bo=k, name=f"bo{k}")
        log.close("success", "done", t_s=0.6, n_bos=3)
    run = read_run(path)
    assert [e["kind"] for e in run.events] == ["bo_start"] * 3 + ["success"]
    assert run.events[0] == {"t_s": pytest.approx(0.011), "kind": "bo_start", "bo": 10, "name": "bo10"}
    assert run.outcome == {"t_s": 0.6, "kind": "success", "reason": "done", "n_bos": 3}
    with path.open("rb") as f:  # step batches and events are in log-time order in the file
        times = [r.log_time for r in StreamReader(f).records if isinstance(r, Message)]
    batches = [m.log_time for m in _step_messages(path)]
    assert len(times) == len(batches) + 2 * 4 and times == sorted(times)  # each event on /events and /log
    # flushed by the events after steps 10, 250, 251, by a full buffer and by the close
    assert batches == [round(t * 1e6) for t in (1, 12, 212, 252, 253, 453)]


def _log_messages(path: Path) -> list[tuple[int, Any]]:
    """(log time, decoded foxglove.Log) of ``/log``, with the protobuf decoder alone."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoders()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[LOG_TOPIC])]


def test_every_event_is_also_a_foxglove_log_message(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, META, FIELDS) as log:
        log.step(0.0, np.zeros(WIDTH, np.float32))
        log.event(0.25, "bo_start", index=0, bo="approach")
        log.event(0.5, "true_end", index=0, bo="approach")
        log.event(0.75, "recovery", src=1, dst=0, reason="bo_timeout")
        log.close("failure", "bo_timeout", t_s=1.0)
    logs, run = _log_messages(path), read_run(path)
    assert len(logs) == len(run.events) == 4
    levels = [Log.Level.Name(msg.level) for _, msg in logs]
    assert levels == ["INFO", "DEBUG", "WARNING", "ERROR"]
    for (t_ns, msg), event in zip(logs, run.events, strict=True):
        assert t_ns == round(event["t_s"] * 1e9) == msg.timestamp.seconds * 10**9 + msg.timestamp.nanos
        assert msg.name == LOG_NAME and msg.message.startswith(event["kind"] + " ")
        shown = {k: v for k, v in event.items() if k != "kind"}
        assert msg.message == log_text(event["kind"], shown)
    assert logs[0][1].message == 'bo_start t_s=0.25 index=0 bo="approach"'


def test_a_log_time_origin_moves_log_times_not_the_simulated_times(tmp_path: Path) -> None:
    origin = 1_798_000_000_123_456_789  # 2026-12-23, ns since the epoch
    rows = _rows(450)
    logs = {}
    for name, at in (("sim", 0), ("wall", origin)):
        logs[name] = tmp_path / f"{name}.mcap"
        with RunLogWriter(logs[name], META, FIELDS, log_time_origin_ns=at) as log:
            for k, row in enumerate(rows):
                log.step(k * DT_S, row)
                if k == 300:
                    log.event(k * DT_S, "bo_start", index=1)
            log.close("success", "done")
    sim, wall = read_run(logs["sim"]), read_run(logs["wall"])
    assert sim.metadata == META and sim.log_time_origin_ns == 0
    assert wall.metadata == {**META, LOG_TIME_ORIGIN_KEY: str(origin)} and wall.log_time_origin_ns == origin
    assert np.array_equal(sim.t_s, wall.t_s) and sim.events == wall.events
    assert all(_same_bits(sim.fields[f], wall.fields[f]) for f in FIELDS)
    for a, b in zip(_step_messages(logs["sim"]), _step_messages(logs["wall"]), strict=True):
        assert b.log_time == a.log_time + origin and a.data == b.data  # stamps inside stay simulated
    assert [t + origin for t, _ in _log_messages(logs["sim"])] == [t for t, _ in _log_messages(logs["wall"])]
    with logs["wall"].open("rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_start_time == origin and stats.message_end_time == origin + round(449 * DT_S * 1e9)


def test_the_log_time_origin_is_the_writers_entry(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=LOG_TIME_ORIGIN_KEY):
        RunLogWriter(tmp_path / "a.mcap", {LOG_TIME_ORIGIN_KEY: "1"}, FIELDS, log_time_origin_ns=5)
    with pytest.raises(ValueError, match="log_time_origin_ns"):
        RunLogWriter(tmp_path / "b.mcap", META, FIELDS, log_time_origin_ns=-1)


def test_nan_and_numpy_in_event_payload(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, META, FIELDS) as log:
        log.step(0.001, np.zeros(WIDTH, np.float32))
        log.event(
            0.001,
            "contact",
            force_n=np.float32("nan"),
            wrench=np.array([1.5, np.inf, -np.inf, np.nan]),
            count=np.int64(3),
            ok=np.bool_(True),
            nested={"a": (float("nan"), 2.0), 3: [np.float64(0.5)]},
        )
        log.close("failure", "force limit", peak_n=float("inf"))
    run = read_run(path)
    ev = run.events[0]
    assert ev["force_n"] is None
    assert ev["wrench"] == [1.5, None, None, None]
    assert ev["count"] == 3 and ev["ok"] is True
    assert ev["nested"] == {"a": [None, 2.0], "3": [0.5]}
    assert run.outcome is not None and run.outcome["peak_n"] is None
    json.dumps(run.events, allow_nan=False)  # strictly valid JSON
    assert json_safe(np.arange(3, dtype=np.int16)) == [0, 1, 2]


def test_context_manager_exception_closes_with_error(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="boom"), RunLogWriter(path, META, FIELDS) as log:
        for k in range(250):
            log.step((k + 1) * DT_S, np.full(WIDTH, k, np.float32))
        raise RuntimeError("boom")
    run = read_run(path)
    assert run.n_steps == 250
    assert run.outcome is not None
    assert run.outcome["kind"] == "error"
    assert run.outcome["reason"] == repr(RuntimeError("boom"))
    assert run.outcome["t_s"] == pytest.approx(0.25)


def test_keyboard_interrupt_closes_with_interrupted(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt), RunLogWriter(path, META, FIELDS) as log:
        for k in range(123):
            log.step((k + 1) * DT_S, np.ones(WIDTH, np.float32))
        raise KeyboardInterrupt
    run = read_run(path)
    assert run.n_steps == 123 and not run.truncated
    assert run.outcome is not None and run.outcome["kind"] == "interrupted"


def test_no_outcome_and_idempotent_close(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, META, FIELDS) as log:
        log.step(0.001, np.ones(WIDTH, np.float32))
    assert log.closed
    log.close("success", "too late")  # no-op
    run = read_run(path)
    assert run.outcome is not None
    assert (run.outcome["kind"], run.outcome["reason"]) == ("error", "writer closed without an outcome")
    assert len(run.events) == 1
    with pytest.raises(RuntimeError):
        log.step(0.002, np.ones(WIDTH, np.float32))
    with pytest.raises(RuntimeError):
        log.event(0.002, "late")


def test_writer_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        RunLogWriter(tmp_path / "a.mcap", {}, {})
    with pytest.raises(ValueError):
        RunLogWriter(tmp_path / "b.mcap", {}, {"Bad-Name": 3})
    with pytest.raises(ValueError):
        RunLogWriter(tmp_path / "c.mcap", {}, {"q": 0})
    with pytest.raises(TypeError):
        RunLogWriter(tmp_path / "d.mcap", {"seed": 7}, FIELDS)  # type: ignore[dict-item]
    with RunLogWriter(tmp_path / "e.mcap", {}, FIELDS) as log:
        with pytest.raises(ValueError, match="shape"):
            log.step(0.0, np.zeros(WIDTH + 1, np.float32))
        with pytest.raises(ValueError, match="time"):
            log.step(float("nan"), np.zeros(WIDTH, np.float32))
        with pytest.raises(ValueError, match="time"):
            log.event(-1.0, "x")
        with pytest.raises(ValueError, match="outcome"):
            log.close("timeout", "not an outcome kind")
        log.close("success", "ok")
    assert read_run(tmp_path / "e.mcap").n_steps == 0


@pytest.mark.parametrize("batched", [True, False], ids=["batched", "per-step"])
def test_truncated_file(tmp_path: Path, batched: bool) -> None:
    rows = _rows(6000, width=100)  # ~2.6 MB: the first half holds at least one whole chunk
    fields = {"pqm": 32, "wrench_cmd": 6, "rest": 62}
    path = tmp_path / "full.mcap"
    (_write if batched else _write_per_step)(path, rows, fields)
    data = path.read_bytes()
    half = tmp_path / "half.mcap"
    half.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="truncated") as err:
        read_run(half)
    assert str(half) in str(err.value) and "\n" not in str(err.value)
    part = read_run(half, allow_truncated=True)
    assert part.truncated and 0 < part.n_steps < 6000
    assert part.metadata == META and part.outcome is None
    assert _same_bits(part.fields["pqm"], rows[: part.n_steps, :32])
    assert part.t_s.tolist() == [round((k + 1) * DT_S * 1e9) / 1e9 for k in range(part.n_steps)]
    if batched:  # only whole batches: a crash loses at most the unflushed rows and the open chunk
        assert part.n_steps % DEFAULT_FLUSH_ROWS == 0
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:100])
    for allow in (False, True):
        with pytest.raises(LogError):
            read_run(tiny, allow_truncated=allow)


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"MCA",
        b"name,value\nseed,7\n",
        np.random.default_rng(1).bytes(5000),
        b"\x89MCAP0\r\n" + bytes(64),
    ],
    ids=["empty", "short", "text", "random", "magic-then-garbage"],
)
def test_not_mcap(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError) as err:
        read_run(path)
    assert str(path) in str(err.value)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="not found"):
        read_run(tmp_path / "nope.mcap")
    with pytest.raises(LogError, match="directory"):
        read_run(tmp_path)


def test_mcap_without_step_schema(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("foo/msg/Bar", "ros2msg", b"float32[3] x\n")
        cid = w.register_channel("/step", "cdr", sid)
        w.add_message(cid, 1, CDR_HEADER + bytes(12), 1)
        w.finish()
    with pytest.raises(LogError, match="not a blendctl run log"):
        read_run(path)


def test_layout_comes_from_schema(tmp_path: Path) -> None:
    path = tmp_path / "custom.mcap"
    values = np.arange(5, dtype="<f4")
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(STEP_SCHEMA_NAME, "ros2msg", b"# custom\nfloat32[2] a\n\nfloat32[3] b\n")
        cid = w.register_channel("/step", "cdr", sid)
        w.add_message(cid, 2_000_000, CDR_HEADER + values.tobytes(), 2_000_000)
        w.finish()
    run = read_run(path)
    assert run.field_names == ("a", "b") and run.metadata == {} and run.outcome is None
    np.testing.assert_array_equal(run.fields["b"], [[2.0, 3.0, 4.0]])
    assert run.t_s.tolist() == [0.002]
    with pytest.raises(ValueError):
        parse_step_msgdef("float64[3] x\n")


@pytest.mark.parametrize("schema_name", [STEP_SCHEMA_NAME, "blendctl_msgs/msg/Step3Bo"])
def test_per_step_logs_read_as_the_batched_ones(tmp_path: Path, schema_name: str) -> None:
    rows = _rows(457)
    events = {10: "bo_start", 250: "bo_end"}
    old, new = tmp_path / "old.mcap", tmp_path / "new.mcap"
    _write_per_step(old, rows, schema_name=schema_name, events=events)
    with RunLogWriter(new, META, FIELDS, step_schema_name=schema_name) as log:
        for k, row in enumerate(rows):
            log.step((k + 1) * DT_S, row)
            if k in events:
                log.event((k + 1) * DT_S, events[k])
        log.close("success", "done")
    assert len(_step_messages(old)) == 457 and len(_step_messages(new)) == 5
    a, b = read_run(old), read_run(new)
    assert a.field_names == b.field_names == tuple(FIELDS)
    assert np.array_equal(a.t_s, b.t_s) and a.t_s.dtype == b.t_s.dtype == np.float64
    assert all(_same_bits(a.fields[name], b.fields[name]) for name in FIELDS)
    assert a.events == b.events and a.metadata == b.metadata == META
    assert not a.truncated and not b.truncated


def test_batch_msgdef_round_trip_and_bad_forms() -> None:
    text = step_batch_msgdef(FIELDS, "blendctl_msgs/msg/Step4Bo")
    assert "blendctl_msgs/Step4Bo[] steps\n" in text and "MSG: blendctl_msgs/Step4Bo\n" in text
    assert parse_step_batch_msgdef(text) == FIELDS
    sep = "=" * 80
    for bad in (
        step_msgdef(FIELDS),  # a row, not a batch
        f"uint64[] stamp_ns\nblendctl_msgs/Step[] steps\n{sep}\nMSG: blendctl_msgs/Other\nfloat32[1] a\n",
        f"uint64[] stamp_ns\nblendctl_msgs/Step[3] steps\n{sep}\nMSG: blendctl_msgs/Step\nfloat32[1] a\n",
        f"float64[] t_s\nblendctl_msgs/Step[] steps\n{sep}\nMSG: blendctl_msgs/Step\nfloat32[1] a\n",
        f"uint64[] stamp_ns\nblendctl_msgs/Step[] steps\n{sep}\nMSG: blendctl_msgs/Step\nfloat64[1] a\n",
    ):
        with pytest.raises(ValueError):
            parse_step_batch_msgdef(bad)


@pytest.mark.parametrize(
    "payload",
    [
        CDR_HEADER,  # no count
        CDR_HEADER + (2).to_bytes(4, "little") + bytes(4 + 16 + 4 + 4 * WIDTH * 2 - 1),  # a byte short
        CDR_HEADER + (1).to_bytes(4, "little") + bytes(4 + 8) + (2).to_bytes(4, "little") + bytes(4 * WIDTH),
        b"\x00\x00\x00\x00"
        + (1).to_bytes(4, "little")
        + bytes(12)
        + (1).to_bytes(4, "little")
        + bytes(4 * WIDTH),
    ],
    ids=["no-count", "short", "counts-differ", "big-endian-header"],
)
def test_malformed_batch(tmp_path: Path, payload: bytes) -> None:
    path = tmp_path / "bad.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(STEP_SCHEMA_NAME + "Batch", "ros2msg", step_batch_msgdef(FIELDS).encode())
        cid = w.register_channel("/step", "cdr", sid)
        w.add_message(cid, 1, payload, 1)
        w.finish()
    with pytest.raises(LogError, match="malformed"):
        read_run(path)


def test_summarize(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, META, FIELDS) as log:
        for k in range(1000):
            log.step((k + 1) * DT_S, np.zeros(WIDTH, np.float32))
            if k == 499:
                log.event((k + 1) * DT_S, "contact")
        log.close("failure", "no socket found")
    s = summarize(read_run(path))
    assert s["n_steps"] == 1000
    assert s["duration_s"] == pytest.approx(0.999)
    assert s["fields"] == FIELDS
    assert (s["outcome"], s["reason"]) == ("failure", "no socket found")
    assert s["n_events"] == 2
    assert s["events"] == [{"kind": "contact", "t_s": 0.5}, {"kind": "failure", "t_s": 1.0}]
    assert s["metadata_keys"] == list(META)
    assert s["truncated"] is False
    json.dumps(s, allow_nan=False)
