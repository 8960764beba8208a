"""Foxglove's topics in a fresh run log, read with the standard decoders (not blendctl's reader).

One real touch trial (MuJoCo, pinocchio, the oracle) with a 2 mm fixture shift is logged; its
file is opened with ``mcap``'s reader and the ``mcap-ros2-support`` and ``mcap-protobuf-support``
decoders, as Foxglove and other MCAP tools would.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yaml
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders
from test_disturbances import SHIFT  # the 2 mm shift in establish contact

from blendctl.executor import run_trial
from blendctl.foxglove import (
    _POSE,
    _STAMP,
    FIXTURE_BELIEVED_FRAME,
    FIXTURE_TRUE_FRAME,
    URDF_ATTACHMENT,
    VIEW_EVERY_N_STEPS,
    WORLD_FRAME,
    Msgdefs,
    _blend_template,
    _float32_template,
    _joint_state_template,
    _RevoluteTurns,
    _tf_template,
    _wrench_template,
    tip_frame_chain,
)
from blendctl.recipe import parse_recipe, recipes_dir
from blendctl.runlog import read_run
from blendctl.sim.robot import JOINT_NAMES, TIP_FRAME
from blendctl.vocabulary import PQM_NAMES, EventKind, Method

REPO = Path(__file__).resolve().parent.parent
TOPICS = {
    "/tf": "tf2_msgs/msg/TFMessage",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/wrench/commanded": "geometry_msgs/msg/WrenchStamped",
    "/wrench/estimated": "geometry_msgs/msg/WrenchStamped",
    "/wrench/true": "geometry_msgs/msg/WrenchStamped",
    "/pqm": "blendctl_msgs/msg/Pqm",
    "/detector": "blendctl_msgs/msg/Detector",
    "/blend": "blendctl_msgs/msg/Blend",
    "/robot_description": "std_msgs/msg/String",
    "/scene": "foxglove.SceneUpdate",
}


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One touch trial with a fixture shift, decoded topic by topic with the standard decoders."""
    data = yaml.safe_load((recipes_dir() / "touch.yaml").read_text(encoding="utf-8"))
    data["simulation"]["disturbances"] = [SHIFT]
    text = yaml.safe_dump(data, sort_keys=False)
    log = tmp_path_factory.mktemp("foxglove") / "touch.mcap"
    run_trial(parse_recipe(text, "touch.yaml"), text, "A", Method.ORACLE, 1, log)
    messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    raw: dict[str, list[bytes]] = defaultdict(list)
    with open(log, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        schemas = {
            ch.topic: reader.get_summary().schemas[ch.schema_id]
            for ch in reader.get_summary().channels.values()
        }
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(TOPICS)):
            messages[channel.topic].append((message.log_time, decoded))
            raw[channel.topic].append(message.data)
        attachments = {a.name: a for a in reader.iter_attachments()}
    return {
        "path": log,
        "messages": messages,
        "raw": raw,
        "schemas": schemas,
        "attachments": attachments,
        "run": read_run(log),
    }


def _transforms(decoded: Any) -> dict[str, tuple[str, pin.SE3]]:
    """child frame -> (parent frame, placement of the child in the parent)."""
    out = {}
    for tr in decoded.transforms:
        t, r = tr.transform.translation, tr.transform.rotation
        placement = pin.XYZQUATToSE3(np.array([t.x, t.y, t.z, r.x, r.y, r.z, r.w]))
        out[tr.child_frame_id] = (tr.header.frame_id, placement)
    return out


def _in_world(frames: dict[str, tuple[str, pin.SE3]], frame: str) -> pin.SE3:
    placement = pin.SE3.Identity()
    while frame != WORLD_FRAME:
        parent, rel = frames[frame]
        placement = rel * placement
        frame = parent
    return placement


def test_every_topic_decodes_with_the_standard_decoders_at_50_hz(logged: dict[str, Any]) -> None:
    run, messages = logged["run"], logged["messages"]
    for topic, schema in TOPICS.items():
        assert logged["schemas"][topic].name == schema, topic
        assert messages[topic], f"{topic}: no message decoded"
    expected = -(-run.n_steps // VIEW_EVERY_N_STEPS)
    for topic in ("/tf", "/joint_states", "/wrench/estimated", "/pqm", "/detector", "/blend"):
        times = np.array([t for t, _ in messages[topic]])
        assert len(times) == expected, topic
        np.testing.assert_allclose(np.diff(times), VIEW_EVERY_N_STEPS * 1e6)  # 20 ms in ns
    assert len(messages["/scene"]) == len(messages["/robot_description"]) == 1


def test_joint_states_name_the_panda_joints_and_carry_the_logged_q(logged: dict[str, Any]) -> None:
    run = logged["run"]
    for t_ns, msg in logged["messages"]["/joint_states"][::25]:
        assert tuple(msg.name) == JOINT_NAMES
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t_ns
        k = int(np.searchsorted(run.t_s, t_ns / 1e9 - 1e-9))
        np.testing.assert_allclose(msg.position, run.fields["q"][k], atol=1e-6)  # /step is float32
        np.testing.assert_allclose(msg.effort, run.fields["tau"][k], rtol=1e-6, atol=1e-5)


def test_the_tf_chain_to_the_tool_tip_is_pinocchios_forward_kinematics(logged: dict[str, Any]) -> None:
    urdf = logged["attachments"][URDF_ATTACHMENT].data.decode()
    model = pin.buildModelFromXML(urdf)  # the attachment parses: the robot pinocchio loads
    data = model.createData()
    tip = model.getFrameId(TIP_FRAME)
    joints = dict(logged["messages"]["/joint_states"])
    for t_ns, msg in logged["messages"]["/tf"][::20]:
        frames = _transforms(msg)
        assert all(tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec == t_ns for tr in msg.transforms)
        chain = tip_frame_chain([(parent, child) for child, (parent, _) in frames.items()])
        assert chain[0] == WORLD_FRAME and chain[1] == "panda_link0" and chain[-1] == TIP_FRAME
        q = np.asarray(joints[t_ns].position)
        pin.framesForwardKinematics(model, data, q)
        fk = data.oMf[tip]
        via_tf = _in_world(frames, TIP_FRAME)
        np.testing.assert_allclose(via_tf.translation, fk.translation, atol=1e-6)
        np.testing.assert_allclose(via_tf.rotation, fk.rotation, atol=1e-6)


def test_the_true_fixture_frame_moves_with_the_shift_and_the_believed_one_stays(
    logged: dict[str, Any],
) -> None:
    run = logged["run"]
    (end,) = [e for e in run.events if e["kind"] == EventKind.DISTURBANCE_END]
    tf = logged["messages"]["/tf"]
    first, last = _transforms(tf[0][1]), _transforms(tf[-1][1])
    for frames in (first, last):
        assert frames[FIXTURE_TRUE_FRAME][0] == frames[FIXTURE_BELIEVED_FRAME][0] == WORLD_FRAME
    moved = last[FIXTURE_TRUE_FRAME][1].translation - first[FIXTURE_TRUE_FRAME][1].translation
    # the bumped part follows its clamp's set-point on a spring (sim/fixtures/mount.py): it has
    # settled 2 mm over by the run's end, and was on its way there when the set-point arrived
    np.testing.assert_allclose(moved, [0.002, 0.0, 0.0], atol=1e-5)
    on_the_way = np.asarray(end["true_feature_m"]) - first[FIXTURE_TRUE_FRAME][1].translation
    assert 0.0015 < on_the_way[0] <= moved[0] + 1e-9
    believed = [float(v) for v in run.metadata["goal_position_m"].split(",")]
    for frames in (first, last):
        np.testing.assert_allclose(frames[FIXTURE_BELIEVED_FRAME][1].translation, believed, atol=1e-12)


def test_the_scene_draws_the_fixture_and_the_tool_locked_to_logged_frames(logged: dict[str, Any]) -> None:
    ((_, scene),) = logged["messages"]["/scene"]
    frames = set(_transforms(logged["messages"]["/tf"][0][1])) | {WORLD_FRAME}
    entities = {e.id: e for e in scene.entities}
    assert {"fixture", "fixture_believed", "tool"} <= set(entities)
    for entity in entities.values():
        assert entity.frame_locked and entity.frame_id in frames
    for name in ("fixture", "fixture_believed", "tool"):
        e = entities[name]
        assert len(e.cubes) + len(e.cylinders) + len(e.spheres) > 0, name
    assert entities["fixture_believed"].cubes[0].color.a < entities["fixture"].cubes[0].color.a


def test_pqms_and_detector_have_named_fields_equal_to_the_step_record(logged: dict[str, Any]) -> None:
    run = logged["run"]
    t_ns, pqm = logged["messages"]["/pqm"][10]
    k = int(np.searchsorted(run.t_s, t_ns / 1e9 - 1e-9))
    np.testing.assert_array_equal([getattr(pqm, name) for name in PQM_NAMES], run.fields["pqm"][k])
    _, det = logged["messages"]["/detector"][10]
    assert {"y_hat", "moving_average", "threshold"} <= set(dir(det))


def test_blend_carries_the_weights_the_bo_and_the_tank_of_the_step_record(logged: dict[str, Any]) -> None:
    run = logged["run"]
    n_bos = run.fields["weights"].shape[1]
    actives = set()
    for t_ns, blend in logged["messages"]["/blend"]:
        k = int(np.searchsorted(run.t_s, t_ns / 1e9 - 1e-9))
        assert len(blend.weights) == n_bos
        np.testing.assert_array_equal(np.array(blend.weights, dtype=np.float32), run.fields["weights"][k])
        np.testing.assert_array_equal(
            np.array([blend.tank_energy_j, blend.valve], dtype=np.float32), run.fields["tank"][k]
        )
        assert blend.active_bo == run.fields["active_bo"][k, 0]
        actives.add(blend.active_bo)
    assert actives == set(range(n_bos + 1))  # every BO, then the post-roll hold


def test_the_robot_description_topic_is_the_attachment(logged: dict[str, Any]) -> None:
    ((_, desc),) = logged["messages"]["/robot_description"]
    assert desc.data == logged["attachments"][URDF_ATTACHMENT].data.decode()


def test_the_step_schema_names_its_layout(logged: dict[str, Any]) -> None:
    with open(logged["path"], "rb") as fh:
        summary = make_reader(fh).get_summary()
    (step,) = [summary.schemas[c.schema_id] for c in summary.channels.values() if c.topic == "/step"]
    n_bos = run_bos = logged["run"].fields["weights"].shape[1]
    assert step.name == f"blendctl_msgs/msg/Step{n_bos}BoBatch" and run_bos == 2
    assert f"MSG: blendctl_msgs/Step{n_bos}Bo\n" in step.data.decode()


def _ros2_encoder(schema: str, msgdef: str) -> Any:
    return serialize_dynamic(schema, msgdef)[schema]


CDR_MSGDEFS = {
    "/tf": Msgdefs.TF_MESSAGE,
    "/joint_states": Msgdefs.JOINT_STATE,
    "/wrench/commanded": Msgdefs.WRENCH_STAMPED,
    "/wrench/estimated": Msgdefs.WRENCH_STAMPED,
    "/wrench/true": Msgdefs.WRENCH_STAMPED,
    "/pqm": Msgdefs.PQM,
    "/detector": Msgdefs.DETECTOR,
    "/blend": Msgdefs.BLEND,
    "/robot_description": Msgdefs.STRING,
}


def test_every_cdr_message_of_the_log_is_what_the_ros2_serializer_writes(logged: dict[str, Any]) -> None:
    # the fixed-layout messages of a real run, byte for byte, re-encoded from their decoded fields
    assert set(CDR_MSGDEFS) == set(TOPICS) - {"/scene"}
    for topic, msgdef in CDR_MSGDEFS.items():
        encode = _ros2_encoder(TOPICS[topic], msgdef)
        decoded, raw = logged["messages"][topic], logged["raw"][topic]
        assert len(decoded) == len(raw) > 0, topic
        for (_, msg), data in list(zip(decoded, raw, strict=True))[::7]:
            assert encode(msg) == data, topic


_STAMP_BYTES = _STAMP.pack(12, 345)
_STAMP_DICT = {"sec": 12, "nanosec": 345}


def test_the_tf_layout_writes_what_the_ros2_serializer_writes() -> None:
    pairs = [(WORLD_FRAME, "a"), ("a", "bb"), ("bb", "c_frame")]
    values = np.random.default_rng(0).standard_normal((3, 7))
    encode = _ros2_encoder("tf2_msgs/msg/TFMessage", Msgdefs.TF_MESSAGE)
    expected = encode(
        {
            "transforms": [
                {
                    "header": {"stamp": _STAMP_DICT, "frame_id": parent},
                    "child_frame_id": child,
                    "transform": {
                        "translation": dict(zip("xyz", v[:3], strict=True)),
                        "rotation": dict(zip("xyzw", v[3:], strict=True)),
                    },
                }
                for (parent, child), v in zip(pairs, values.tolist(), strict=True)
            ]
        }
    )
    tf = _tf_template(pairs)
    slots = [part for v in values for part in (_STAMP_BYTES, _POSE.pack(*v))]
    assert tf.sizes == (8, 56) * 3
    assert tf.join(slots) == expected


def test_the_joint_state_and_wrench_layouts_write_what_the_ros2_serializer_writes() -> None:
    q, dq, tau, wrench = np.random.default_rng(1).standard_normal((4, 7))
    encode = _ros2_encoder("sensor_msgs/msg/JointState", Msgdefs.JOINT_STATE)
    header = {"stamp": _STAMP_DICT, "frame_id": ""}
    expected = encode(
        {
            "header": header,
            "name": JOINT_NAMES,
            "position": q.tolist(),
            "velocity": dq.tolist(),
            "effort": tau.tolist(),
        }
    )
    joints = _joint_state_template(JOINT_NAMES)
    assert joints.join((_STAMP_BYTES, q.tobytes(), dq.tobytes(), tau.tobytes())) == expected
    encode = _ros2_encoder("geometry_msgs/msg/WrenchStamped", Msgdefs.WRENCH_STAMPED)
    force, torque = (dict(zip("xyz", v, strict=True)) for v in wrench[:6].reshape(2, 3).tolist())
    expected = encode(
        {"header": {**header, "frame_id": WORLD_FRAME}, "wrench": {"force": force, "torque": torque}}
    )
    assert _wrench_template(WORLD_FRAME).join((_STAMP_BYTES, wrench[:6].tobytes())) == expected


def test_the_pqm_and_detector_layouts_write_what_the_ros2_serializer_writes() -> None:
    pqm = np.arange(len(PQM_NAMES), dtype=np.float32) / 8  # exact in float32
    encode = _ros2_encoder("blendctl_msgs/msg/Pqm", Msgdefs.PQM)
    expected = encode(dict(zip(PQM_NAMES, pqm.tolist(), strict=True)))
    assert _float32_template(len(PQM_NAMES)).join((pqm.tobytes(),)) == expected
    det = np.array([0.25, float("nan"), -1.5], dtype=np.float32)
    encode = _ros2_encoder("blendctl_msgs/msg/Detector", Msgdefs.DETECTOR)
    expected = encode(dict(zip(("y_hat", "moving_average", "threshold"), det.tolist(), strict=True)))
    assert _float32_template(2, 1).join((det[:2].tobytes(), det[2:].tobytes())) == expected


def test_the_blend_layout_writes_what_the_ros2_serializer_writes() -> None:
    weights, active, tank = [0.25, 0.75, 0.0], 1, [3.5, 0.5]  # exact in float32
    encode = _ros2_encoder("blendctl_msgs/msg/Blend", Msgdefs.BLEND)
    expected = encode({"weights": weights, "active_bo": active, "tank_energy_j": tank[0], "valve": tank[1]})
    blend = _blend_template(len(weights))
    f4 = np.array([*weights, *tank], dtype="<f4").tobytes()
    assert blend.join((f4[:12], active.to_bytes(4, "little"), f4[12:])) == expected


def _resolve(message: Any, path: str) -> Any:
    """A Foxglove message path's field part (``wrench.force.x``, ``tank[1]``) on a decoded message."""
    value = message
    for part in path.split("."):
        name, _, index = part.partition("[")
        value = getattr(value, name)
        if index:
            value = value[int(index.rstrip("]"))]
    return value


def test_the_shipped_layout_reads_topics_and_fields_the_log_has(logged: dict[str, Any]) -> None:
    layout = json.loads((REPO / "docs" / "foxglove" / "blendctl.json").read_text(encoding="utf-8"))
    panels = layout["configById"]
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    assert any("weights" in p for p in paths) and any("tank" in p for p in paths)
    assert any("/detector" in p for p in paths) and any("/wrench/estimated" in p for p in paths)
    assert not [p for p in paths if p.startswith("/step")]  # batches of steps: no time series to plot
    with open(logged["path"], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        first: dict[str, Any] = {"/events": None}  # JSON: Foxglove reads it as is
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=[*TOPICS, "/step"]):
            first.setdefault(channel.topic, decoded)
    n_bos = logged["run"].fields["weights"].shape[1]
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in first, path
        if "weights[" in field and int(field.split("[")[1].rstrip("]")) >= n_bos:
            continue  # a process with fewer BOs than the layout plots
        assert np.isfinite(float(_resolve(first[topic], field))) or "detector" in topic, path
    (urdf,) = [cfg["layers"]["panda"] for cfg in panels.values() if "layers" in cfg]
    assert urdf["layerId"] == "foxglove.Urdf" and urdf["topic"] in first
    assert panels["RawMessages!events"]["topicPath"] in first


def _poses(turns: _RevoluteTurns, angles: np.ndarray) -> np.ndarray:
    return np.frombuffer(b"".join(turns.poses(angles)), dtype="<f8").reshape(-1, 7)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_revolute_turns_are_pinocchios_joint_placement_times_the_turn(axis: int) -> None:
    rng = np.random.default_rng(axis)
    placements = np.array([pin.SE3ToXYZQUAT(pin.SE3.Random()) for _ in range(6)])
    angles = rng.uniform(-3.0, 3.0, 6)
    got = _poses(_RevoluteTurns(placements, np.full(6, axis), np.arange(6)), angles)
    for m, q, out in zip(placements, angles, got, strict=True):
        turn = np.zeros(3)
        turn[axis] = q
        expected = pin.XYZQUATToSE3(m) * pin.SE3(pin.exp3(turn), np.zeros(3))
        np.testing.assert_allclose(pin.XYZQUATToSE3(out).homogeneous, expected.homogeneous, atol=1e-12)


def _revolute_placements_numpy(placements: np.ndarray, axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The former /tf code (numpy, vectorised), kept as the reference the logs were written with."""
    half = 0.5 * np.asarray(angles)
    s, c = np.sin(half), np.cos(half)
    v, w = placements[:, 3:6], placements[:, 6]
    out = placements.copy()
    rows = np.arange(len(axes))
    vxe = np.zeros_like(v)
    a, b = (axes + 1) % 3, (axes + 2) % 3
    vxe[rows, a] = v[rows, b]
    vxe[rows, b] = -v[rows, a]
    out[:, 3:6] = c[:, None] * v + s[:, None] * vxe
    out[rows, 3 + axes] += w * s
    out[:, 6] = w * c - s * v[rows, axes]
    return out


def test_revolute_turns_are_bit_for_bit_the_former_vectorised_code() -> None:
    # the same float64 operations in the same order: signed zeros and the last bit included
    rng = np.random.default_rng(7)
    r = np.sqrt(0.5)
    panda_like = [[0, 0, 0.333, 0, 0, 0, 1], [0, -0.316, 0, r, 0, 0, r], [0.0825, 0, 0, -r, 0, 0, r]]
    signed_zeros = [[0.0, -0.0, 0.0, -0.0, 0.0, -0.0, 1.0], [-0.0, 0.0, -0.0, 0.0, -1.0, 0.0, -0.0]]
    random = [pin.SE3ToXYZQUAT(pin.SE3.Random()) for _ in range(5)]
    placements = np.array(panda_like + signed_zeros + random, dtype=float)
    n = len(placements)
    special = [0.0, -0.0, np.pi, -np.pi, 2 * np.pi, 1e-300, -1e-17, 1e3]
    for axes in (np.full(n, 0), np.full(n, 1), np.full(n, 2), rng.integers(0, 3, n)):
        turns = _RevoluteTurns(placements, axes, np.arange(n)[::-1])
        for angles in [np.array((special * 2)[:n]), *rng.uniform(-4.0, 4.0, (20, n))]:
            expected = _revolute_placements_numpy(placements, axes, angles[::-1])
            assert _poses(turns, angles).tobytes() == expected.tobytes()
