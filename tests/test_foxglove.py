"""Foxglove's topics in a fresh run log, read with the standard decoders (not blendctl's reader).

One real touch trial (MuJoCo, pinocchio, the oracle) with a 2 mm fixture shift is logged, as the
CLI would (its command line names the venv's ``blendctl`` script); its file is opened with
``mcap``'s reader and the ``mcap-ros2-support`` and ``mcap-protobuf-support`` decoders, as
Foxglove and other MCAP tools would. The arm's meshes are found in the log alone, and no string
of the file names a path of the machine that wrote it.
"""

from __future__ import annotations

import json
import struct
import sys
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yaml
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders
from test_disturbances import SHIFT  # the 2 mm shift in establish contact

from blendctl.executor import run_trial
from blendctl.foxglove import (
    _POSE,
    _STAMP,
    _STL_TRIANGLE,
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
    glb_mesh,
    stl_triangles,
    tip_frame_chain,
    vertex_normals,
)
from blendctl.foxglove_layout import shipped_layouts
from blendctl.recipe import parse_recipe, recipes_dir
from blendctl.runlog import read_run
from blendctl.sim.robot import JOINT_NAMES, TIP_FRAME, panda_urdf_path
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
    "/log": "foxglove.Log",
}


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One touch trial with a fixture shift, decoded topic by topic with the standard decoders."""
    data = yaml.safe_load((recipes_dir() / "touch.yaml").read_text(encoding="utf-8"))
    data["simulation"]["disturbances"] = [SHIFT]
    text = yaml.safe_dump(data, sort_keys=False)
    log = tmp_path_factory.mktemp("foxglove") / "touch.mcap"
    argv = sys.argv
    sys.argv = [str(Path(sys.prefix) / "bin" / "blendctl"), "run", "touch", "--pos", "A"]  # as the CLI's
    started_ns = time.time_ns()
    try:
        run_trial(parse_recipe(text, "touch.yaml"), text, "A", Method.ORACLE, 1, log)
    finally:
        sys.argv = argv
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
        "started_ns": started_ns,
    }


def _step_index(logged: dict[str, Any], t_ns: int) -> int:
    """The ``/step`` row of a Foxglove message at log time ``t_ns`` (the run's origin taken off)."""
    run = logged["run"]
    return int(np.searchsorted(run.t_s, (t_ns - run.log_time_origin_ns) / 1e9 - 1e-9))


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


@pytest.mark.slow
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
    assert len(messages["/log"]) == len(run.events)


@pytest.mark.slow
def test_joint_states_name_the_panda_joints_and_carry_the_logged_q(logged: dict[str, Any]) -> None:
    run = logged["run"]
    for t_ns, msg in logged["messages"]["/joint_states"][::25]:
        assert tuple(msg.name) == JOINT_NAMES
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t_ns
        k = _step_index(logged, t_ns)
        np.testing.assert_allclose(msg.position, run.fields["q"][k], atol=1e-6)  # /step is float32
        np.testing.assert_allclose(msg.effort, run.fields["tau"][k], rtol=1e-6, atol=1e-5)


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_pqms_and_detector_have_named_fields_equal_to_the_step_record(logged: dict[str, Any]) -> None:
    run = logged["run"]
    t_ns, pqm = logged["messages"]["/pqm"][10]
    k = _step_index(logged, t_ns)
    np.testing.assert_array_equal([getattr(pqm, name) for name in PQM_NAMES], run.fields["pqm"][k])
    _, det = logged["messages"]["/detector"][10]
    assert {"y_hat", "moving_average", "threshold"} <= set(dir(det))


@pytest.mark.slow
def test_blend_carries_the_weights_the_bo_and_the_tank_of_the_step_record(logged: dict[str, Any]) -> None:
    run = logged["run"]
    n_bos = run.fields["weights"].shape[1]
    actives = set()
    for t_ns, blend in logged["messages"]["/blend"]:
        k = _step_index(logged, t_ns)
        assert len(blend.weights) == n_bos
        np.testing.assert_array_equal(np.array(blend.weights, dtype=np.float32), run.fields["weights"][k])
        np.testing.assert_array_equal(
            np.array([blend.tank_energy_j, blend.valve], dtype=np.float32), run.fields["tank"][k]
        )
        assert blend.active_bo == run.fields["active_bo"][k, 0]
        actives.add(blend.active_bo)
    assert actives == set(range(n_bos + 1))  # every BO, then the post-roll hold


@pytest.mark.slow
def test_the_robot_description_topic_is_the_attachment(logged: dict[str, Any]) -> None:
    ((_, desc),) = logged["messages"]["/robot_description"]
    assert desc.data == logged["attachments"][URDF_ATTACHMENT].data.decode()


@pytest.mark.slow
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


@pytest.mark.slow
def test_every_cdr_message_of_the_log_is_what_the_ros2_serializer_writes(logged: dict[str, Any]) -> None:
    # the fixed-layout messages of a real run, byte for byte, re-encoded from their decoded fields
    assert set(CDR_MSGDEFS) == set(TOPICS) - {"/scene", "/log"}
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


def _layout_paths(layout: dict[str, Any]) -> list[str]:
    return [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]


def test_the_committed_layouts_are_the_generated_ones_one_per_shipped_process() -> None:
    folder = REPO / "docs" / "foxglove"
    committed = {p.name: p.read_text(encoding="utf-8") for p in folder.glob("*.json")}
    assert committed == shipped_layouts(), "stale layouts: python -m blendctl.foxglove_layout"
    assert set(committed) == {f"{p.stem}.json" for p in recipes_dir().glob("*.yaml")}
    for name, text in committed.items():
        recipe = parse_recipe(
            (recipes_dir() / name.replace(".json", ".yaml")).read_text(encoding="utf-8"), name
        )
        paths = [p for p in _layout_paths(json.loads(text)) if p.startswith("/blend.weights")]
        assert paths == [f"/blend.weights[{i}]" for i in range(len(recipe.bos))], name  # one line per BO


@pytest.mark.slow
def test_the_touch_layout_reads_topics_and_fields_the_log_has(logged: dict[str, Any]) -> None:
    layout = json.loads((REPO / "docs" / "foxglove" / "touch.json").read_text(encoding="utf-8"))
    panels, paths = layout["configById"], _layout_paths(layout)
    assert any("weights" in p for p in paths) and any("tank" in p for p in paths)
    assert any("/detector" in p for p in paths) and any("/wrench/estimated" in p for p in paths)
    assert not [p for p in paths if p.startswith("/step")]  # batches of steps: no time series to plot
    with open(logged["path"], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        first: dict[str, Any] = {"/events": None}  # JSON: Foxglove reads it as is
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=[*TOPICS, "/step"]):
            first.setdefault(channel.topic, decoded)
    for path in paths:  # every line of every plot has a number (NaN: the oracle has no detector)
        topic, _, field = path.partition(".")
        assert topic in first, path
        assert np.isfinite(float(_resolve(first[topic], field))) or "detector" in topic, path
    (three_d,) = [cfg for cfg in panels.values() if "layers" in cfg]
    assert not [layer for layer in three_d["layers"].values() if layer["layerId"] == "foxglove.Urdf"]
    assert three_d["topics"]["/scene"]["visible"] and "/scene" in first
    assert (
        panels["RosOut!log"]["topicToRender"] == "/log" and logged["schemas"]["/log"].name == "foxglove.Log"
    )
    assert panels["RawMessages!events"]["topicPath"] in first


def _glb(data: bytes) -> tuple[dict[str, Any], bytes]:
    """A glTF binary's JSON and its binary chunk, by the glTF 2.0 container layout."""
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_len, json_type = struct.unpack_from("<I4s", data, 12)
    assert json_type == b"JSON"
    gltf = json.loads(data[20 : 20 + json_len])
    bin_len, bin_type = struct.unpack_from("<I4s", data, 20 + json_len)
    assert bin_type == b"BIN\x00"
    return gltf, data[28 + json_len : 28 + json_len + bin_len]


def _stl_bounds(path: Path) -> np.ndarray:
    """(2, 3) min and max corner of a binary STL's vertices [m]."""
    raw = path.read_bytes()
    (n,) = struct.unpack_from("<I", raw, 80)
    records = np.frombuffer(
        raw, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), count=n, offset=84
    )
    vertices = records["v"].reshape(-1, 3)
    return np.stack([vertices.min(axis=0), vertices.max(axis=0)])


@pytest.mark.slow
def test_every_mesh_the_arm_needs_is_inside_the_log(logged: dict[str, Any]) -> None:
    # Foxglove's view of it: the URDF attachment names the links and their meshes (never a file of
    # this machine), /scene holds each link's meshes as glTF binary in the link's /tf frame
    urdf = ET.fromstring(logged["attachments"][URDF_ATTACHMENT].data)
    needed = {
        link.get("name"): [m.get("filename") for m in link.iterfind("collision/geometry/mesh")]
        for link in urdf.iter("link")
        if link.find("visual/geometry/mesh") is not None or link.find("collision/geometry/mesh") is not None
    }
    assert set(needed) == {f"panda_link{i}" for i in range(8)}  # the gripper is off; link8 has no mesh
    assert all(name.startswith("package://example-robot-data/") for m in needed.values() for name in m)
    ((_, scene),) = logged["messages"]["/scene"]
    frames = set(_transforms(logged["messages"]["/tf"][0][1]))
    drawn = {e.frame_id: e for e in scene.entities if e.models}
    assert set(drawn) == set(needed) <= frames
    share = panda_urdf_path().parents[4]  # the installed package: here only to check the copies
    for link, files in needed.items():
        entity = drawn[link]
        assert entity.frame_locked and len(entity.models) == len(files) == 1
        (model,) = entity.models
        assert model.url == "" and model.media_type == "model/gltf-binary" and model.override_color
        gltf, blob = _glb(model.data)
        (mesh,) = gltf["meshes"]
        (primitive,) = mesh["primitives"]
        positions = gltf["accessors"][primitive["attributes"]["POSITION"]]
        assert positions["count"] > 0 and gltf["buffers"][0]["byteLength"] == len(blob)
        assert gltf["accessors"][primitive["attributes"]["NORMAL"]]["count"] == positions["count"]
        # glTF is y-up: Foxglove turns it by +90 deg about x, which maps (x, y, z) to (x, -z, y)
        lo, hi = np.array(positions["min"]), np.array(positions["max"])
        bounds = np.array([[lo[0], -hi[2], lo[1]], [hi[0], -lo[2], hi[1]]])
        stl = share / files[0].removeprefix("package://")
        np.testing.assert_allclose(bounds, _stl_bounds(stl), atol=1e-6)


def test_a_binary_stl_becomes_a_glb_of_shared_vertices_turned_to_y_up(tmp_path: Path) -> None:
    corners = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]], dtype="<f4")  # a tetrahedron [m]
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    records = np.zeros(len(faces), dtype=_STL_TRIANGLE)
    records["vertices"] = corners[np.array(faces)]
    stl = tmp_path / "tetra.stl"
    stl.write_bytes(bytes(80) + struct.pack("<I", len(faces)) + records.tobytes())
    np.testing.assert_array_equal(stl_triangles(str(stl)), corners[np.array(faces)])
    gltf, blob = _glb(glb_mesh(str(stl)))
    indices_view, positions_view, normals_view = gltf["bufferViews"]
    indices = np.frombuffer(blob, "<u4", count=12, offset=indices_view.get("byteOffset", 0))
    positions = np.frombuffer(blob, "<f4", count=12, offset=positions_view["byteOffset"]).reshape(4, 3)
    x, y, z = positions.T  # glTF's y-up: Foxglove's turn by +90 deg about x gives back (x, -z, y)
    np.testing.assert_array_equal(
        np.stack([x, -z, y], axis=1)[indices].reshape(-1, 3, 3), corners[np.array(faces)]
    )
    assert gltf["accessors"][1]["min"] == positions.min(axis=0).tolist()
    normals = np.frombuffer(blob, "<f4", count=12, offset=normals_view["byteOffset"]).reshape(4, 3)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-6)
    assert (np.sum(normals * (positions - positions.mean(axis=0)), axis=1) > 0).all()  # outward
    (tmp_path / "ascii.stl").write_text("solid tetra\nendsolid tetra\n")
    with pytest.raises(ValueError, match=r"ascii\.stl: not a binary STL"):
        stl_triangles(str(tmp_path / "ascii.stl"))


def test_vertex_normals_of_an_octahedron_point_to_its_corners() -> None:
    corners = np.vstack([np.eye(3), -np.eye(3)])  # +x, +y, +z, -x, -y, -z: four equal faces each
    triangles = []
    for sx, sy, sz in ((x, y, z) for x in (0, 3) for y in (1, 4) for z in (2, 5)):
        a, b, c = corners[[sx, sy, sz]]
        outward = np.dot(np.cross(b - a, c - a), a + b + c) > 0
        triangles.append((sx, sy, sz) if outward else (sx, sz, sy))
    normals = vertex_normals(corners, np.array(triangles))
    np.testing.assert_allclose(normals, corners, atol=1e-12)


def _strings_of_the_file(path: Path) -> bytes:
    """Every byte a reader sees in an MCAP file: messages, attachments, metadata, schemas, channels."""
    parts: list[bytes] = []
    with path.open("rb") as fh:
        for record in StreamReader(fh).records:  # chunks decompressed
            if isinstance(record, Message):
                parts.append(record.data)
            elif isinstance(record, Attachment):
                parts += [record.name.encode(), record.media_type.encode(), record.data]
            elif isinstance(record, Metadata):
                parts += [f"{k}={v}".encode() for k, v in record.metadata.items()]
            elif isinstance(record, Schema):
                parts += [record.name.encode(), record.data]
            elif isinstance(record, Channel):
                parts += [record.topic.encode(), json.dumps(record.metadata).encode()]
    return b"\n".join(parts)


@pytest.mark.slow
def test_no_string_of_the_log_names_a_path_of_the_machine_that_wrote_it(logged: dict[str, Any]) -> None:
    content = _strings_of_the_file(logged["path"])
    assert b"recipe_yaml=" in content and b"panda_link0" in content  # the metadata and the URDF are read
    roots = {sys.prefix, str(Path(sys.prefix).resolve()), str(REPO), str(logged["path"].parent)}
    for needle in [*roots, "site-packages", "dist-packages", "cmeel.prefix"]:
        assert needle.encode() not in content, needle


@pytest.mark.slow
def test_the_log_topic_carries_every_event_at_its_log_time(logged: dict[str, Any]) -> None:
    run, logs = logged["run"], logged["messages"]["/log"]
    origin = run.log_time_origin_ns
    assert [msg.message.split(" ")[0] for _, msg in logs] == [e["kind"] for e in run.events]
    for (t_ns, msg), event in zip(logs, run.events, strict=True):
        assert (
            t_ns == origin + round(event["t_s"] * 1e9) == msg.timestamp.seconds * 10**9 + msg.timestamp.nanos
        )
        assert msg.name == "blendctl" and f"t_s={event['t_s']!r}" in msg.message
    levels = {
        event["kind"]: Log.Level.Name(msg.level) for (_, msg), event in zip(logs, run.events, strict=True)
    }
    assert levels["bo_start"] == levels["success"] == "INFO" and levels["true_end"] == "DEBUG"


@pytest.mark.slow
def test_log_time_is_the_wall_clock_start_plus_the_simulated_time(logged: dict[str, Any]) -> None:
    run = logged["run"]
    origin = run.log_time_origin_ns
    assert logged["started_ns"] <= origin <= time.time_ns()  # the run's start: Foxglove shows its date
    with open(logged["path"], "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    assert stats.message_start_time == origin and run.t_s[0] == 0.0  # the reader stays in simulated s
    assert stats.message_end_time == origin + round(run.events[-1]["t_s"] * 1e9)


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
