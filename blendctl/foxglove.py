"""Foxglove-native topics of a run log: what Foxglove's 3D, Plot and Raw Messages panels draw.

``/step`` keeps every control step for :func:`~blendctl.runlog.read_run`, in batches of rows that
Foxglove decodes but cannot plot against time; beside it a log carries, at
:data:`VIEW_EVERY_N_STEPS` (50 Hz of the 1 kHz loop), messages of well-known schemas:

========================  =====================================  =====================================
topic                     schema (encoding)                      content
========================  =====================================  =====================================
``/tf``                   ``tf2_msgs/msg/TFMessage`` (CDR)        the robot's links at the measured q
                                                                 (pinocchio's joint placements, each
                                                                 turned by its angle),
                                                                 the tool tip, the true and the
                                                                 believed fixture frame
``/joint_states``         ``sensor_msgs/msg/JointState`` (CDR)    q, q_dot, tau by the Panda's joint names
``/wrench/commanded``     ``geometry_msgs/msg/WrenchStamped``     f'_ctrl of (20)
``/wrench/estimated``     ``geometry_msgs/msg/WrenchStamped``     the observer's f_ext
``/wrench/true``          ``geometry_msgs/msg/WrenchStamped``     the simulator's contact wrench (truth)
``/pqm``                  ``blendctl_msgs/msg/Pqm`` (CDR)         the 32 PQMs of (7)-(9), by name
``/detector``             ``blendctl_msgs/msg/Detector`` (CDR)    y_hat, its moving average, delta
``/blend``                ``blendctl_msgs/msg/Blend`` (CDR)       w_BO of (16)-(19) per BO, the current
                                                                 BO, E_tank of (25) and the valve rho
``/robot_description``    ``std_msgs/msg/String`` (CDR), once     the URDF pinocchio loads, its meshes
                                                                 named ``package://example-robot-data/``
``/scene``                ``foxglove.SceneUpdate`` (protobuf),    the arm's links as embedded meshes,
                          once                                   the fixture and the tool as
                                                                 primitives, locked to their frames
========================  =====================================  =====================================

The run log itself adds ``/log`` (``foxglove.Log``: the events, for the Log panel;
:mod:`blendctl.runlog`). The URDF is also stored as the attachment ``robot_description.urdf``.
Wrenches are expressed in the base frame (``world``) about the tool tip, as ``/step`` logs them.
Every message is stamped with its log time, the writer's origin plus the simulated time
(:mod:`blendctl.runlog`), so that the frames of ``/tf`` are found at the time Foxglove plays.

The arm is drawn from the log alone, on any machine: each link of the URDF that has a mesh is one
``/scene`` entity in that link's frame (which ``/tf`` moves), holding the mesh as glTF binary
(:data:`ARM_MESH_ELEMENT`, :func:`link_meshes`). The URDF names its meshes by ``package://``
names, which Foxglove cannot fetch without ROS; its own layer is therefore left out of the shipped
layouts (:mod:`blendctl.foxglove_layout`).

The per-step messages have a fixed layout (every string and sequence length is known when the log
opens), so each is built once (:class:`CdrLayout`) as its constant bytes around slots for the
numbers: a step's views cost two numpy calls per number type (every float64, every float32 number
as bytes, which the messages slice), a few ``struct`` packs (the stamp, the joints' poses) and one
``bytes.join`` per message, instead of a generic serializer's per-field Python calls. Decoders never
see the difference; ``tests/test_foxglove.py`` compares every layout with ``mcap-ros2-support``'s
serializer and reads every topic with ``mcap-ros2-support`` and ``mcap-protobuf-support``.
"""

from __future__ import annotations

import functools
import itertools
import math
import struct
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import pinocchio as pin

from blendctl.sim.robot import JOINT_NAMES, TIP_FRAME, portable_urdf
from blendctl.state import F64
from blendctl.step_record import step_fields, step_starts
from blendctl.vocabulary import PQM_NAMES

if TYPE_CHECKING:
    from blendctl.dynamics import PandaDynamics
    from blendctl.runlog import RunLogWriter
    from blendctl.sim.fixtures.base import FixturePose
    from blendctl.sim.scene import World

__all__ = [
    "VIEW_EVERY_N_STEPS",
    "WORLD_FRAME",
    "CdrLayout",
    "FoxgloveViews",
    "LinkMesh",
    "Msgdefs",
    "link_meshes",
]

VIEW_EVERY_N_STEPS = 20
"""Control steps between two messages of each Foxglove topic (50 Hz at 1 kHz)."""

WORLD_FRAME = "world"
"""Root of the frame tree: MuJoCo's world, in which the robot base stands."""

FIXTURE_TRUE_FRAME = "fixture_true"
"""Where the fixture really is (it moves when a disturbance shifts it)."""

FIXTURE_BELIEVED_FRAME = "fixture_believed"
"""Where the controller believes the fixture is (the recipe's position)."""

URDF_ATTACHMENT = "robot_description.urdf"
"""Name of the MCAP attachment holding the URDF."""

ARM_MESH_ELEMENT = "collision"
"""Which meshes of the URDF draw the arm in ``/scene``: ``collision``, example-robot-data's STL
hulls (2100 triangles for the eight links: 58 KB as glTF binary with normals, 35 KB
zstd-compressed; a touch log of 1.48 MB grows 28 KB, 2 %), rather than ``visual``, its COLLADA
files (127 000 triangles with colours: 3.8 MB compressed, more than a whole touch log)."""

ARM_MEDIA_TYPE = "model/gltf-binary"
"""Media type of the arm's meshes in ``/scene``: glTF binary, which Foxglove turns from glTF's
y-up to its z-up whatever its mesh settings (an STL's turn depends on a viewer setting)."""

ARM_RGBA = (0.92, 0.92, 0.92, 1.0)
"""Colour of the arm's links in ``/scene`` (the Panda's white)."""

_SEP = "=" * 80 + "\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> str:
    """A ROS 2 message definition with its dependencies, in the concatenated ``ros2msg`` form."""
    return main + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


class Msgdefs:
    """ROS 2 message definitions of the Foxglove topics (the ROS 2 interfaces, as ``ros2msg``)."""

    TF_MESSAGE = _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        (
            "geometry_msgs/TransformStamped",
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
        ),
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Transform", "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
        ("geometry_msgs/Vector3", _VECTOR3),
        ("geometry_msgs/Quaternion", _QUATERNION),
    )
    JOINT_STATE = _msgdef(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
    )
    WRENCH_STAMPED = _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Wrench", "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"),
        ("geometry_msgs/Vector3", _VECTOR3),
    )
    STRING = "string data\n"
    PQM = "".join(f"float32 {name}\n" for name in PQM_NAMES)
    DETECTOR = (
        "# y_hat of the current BO's detector, its moving average, and the threshold delta it must\n"
        "# reach (NaN where the BO has no learned detector)\n"
        "float32 y_hat\nfloat32 moving_average\nfloat32 threshold\n"
    )
    BLEND = (
        "# blend weight w_BO of (16)-(19) of each BO of the recipe, in recipe order\n"
        "float32[] weights\n"
        "# index of the current BO (the number of BOs during the post-roll hold)\n"
        "uint32 active_bo\n"
        "# energy tank of (25)-(27): E_tank [J] and the valve rho that gated the wrench (1 open, 0 closed)\n"
        "float32 tank_energy_j\nfloat32 valve\n"
    )


class CdrLayout:
    """A fixed-layout CDR message (little endian): constants written once, numbers in place.

    Build it field by field in the message's order; every ``*_slot`` method returns the byte
    offset to write that number (or array) at, honouring CDR's alignment (to the value's size,
    counted from the end of the 4-byte encapsulation header). :meth:`template` gives the constant
    bytes that the slots' numbers are spliced into.
    """

    def __init__(self) -> None:
        self._buf = bytearray(b"\x00\x01\x00\x00")  # encapsulation: plain CDR, little endian

    def _align(self, size: int) -> None:
        pad = (-(len(self._buf) - 4)) % size
        self._buf.extend(b"\x00" * pad)

    def uint32(self, value: int) -> None:
        """A constant uint32 (also a sequence length)."""
        self._align(4)
        self._buf.extend(int(value).to_bytes(4, "little"))

    def string(self, text: str) -> None:
        """A constant string."""
        raw = text.encode() + b"\x00"
        self.uint32(len(raw))
        self._buf.extend(raw)

    def _slot(self, alignment: int, size: int) -> int:
        """``size`` zero bytes aligned to ``alignment``; their offset."""
        self._align(alignment)
        at = len(self._buf)
        self._buf.extend(b"\x00" * size)
        return at

    def stamp_slot(self) -> int:
        """A ``builtin_interfaces/Time`` (int32 sec, uint32 nanosec); its offset."""
        return self._slot(4, 8)

    def float64_slot(self, n: int) -> int:
        """``n`` consecutive float64 values; the offset of the first."""
        return self._slot(8, 8 * n)

    def uint32_slot(self) -> int:
        """One uint32 value; its offset."""
        return self._slot(4, 4)

    def float32_slot(self, n: int) -> int:
        """``n`` consecutive float32 values; the offset of the first."""
        return self._slot(4, 4 * n)

    def header(self, frame_id: str) -> int:
        """A ``std_msgs/Header`` with a constant frame id; the offset of its stamp."""
        at = self.stamp_slot()
        self.string(frame_id)
        return at

    def template(self) -> np.ndarray:
        """The message with every slot zero, as a uint8 array."""
        return np.frombuffer(bytes(self._buf), dtype=np.uint8).copy()


_STAMP = struct.Struct("<II")
"""A ``builtin_interfaces/Time`` as CDR lays it: sec (non-negative here), nanosec."""

_POSE = struct.Struct("<7d")
"""A ``geometry_msgs/Transform``: translation x, y, z, rotation x, y, z, w (float64)."""

_UINT32 = struct.Struct("<I")


class _Spliced:
    """A fixed-layout CDR message as its constant bytes around variable runs: one join encodes it.

    ``slots`` are the (offset, size in bytes) of the layout's variable runs, in message order;
    :meth:`join` puts one value of that size in each. Encoding a message then costs one list
    assignment and one ``bytes.join``, no numpy call and no Python call per field.
    """

    def __init__(self, layout: CdrLayout, slots: Sequence[tuple[int, int]]) -> None:
        raw = layout.template().tobytes()
        parts: list[bytes] = []
        end = 0
        for at, size in slots:
            if at < end:
                raise ValueError(f"slot at byte {at} overlaps the one before it (ending at byte {end})")
            parts += [raw[end:at], b""]
            end = at + size
        self._parts = [*parts, raw[end:]]
        self.sizes = tuple(size for _, size in slots)
        """Bytes of each slot, in message order."""

    def join(self, values: Sequence[bytes]) -> bytes:
        """The message with ``values`` (one per slot, of :attr:`sizes` bytes) in its slots."""
        parts = self._parts
        parts[1::2] = values
        return b"".join(parts)


def _tf_template(pairs: Sequence[tuple[str, str]]) -> _Spliced:
    """A ``TFMessage`` of the (parent, child) frame pairs; slots: each transform's stamp and pose."""
    lay = CdrLayout()
    lay.uint32(len(pairs))
    slots = []
    for parent, child in pairs:
        slots.append((lay.header(parent), _STAMP.size))
        lay.string(child)
        slots.append((lay.float64_slot(7), _POSE.size))  # translation xyz, rotation xyzw: contiguous
    return _Spliced(lay, slots)


def _joint_state_template(names: Sequence[str]) -> _Spliced:
    """A ``JointState`` of ``names``; slots: the stamp, then position, velocity, effort (float64)."""
    lay = CdrLayout()
    slots = [(lay.header(""), _STAMP.size)]
    lay.uint32(len(names))
    for name in names:
        lay.string(name)
    for _ in range(3):  # position, velocity, effort
        lay.uint32(len(names))
        slots.append((lay.float64_slot(len(names)), 8 * len(names)))
    return _Spliced(lay, slots)


def _wrench_template(frame_id: str) -> _Spliced:
    """A ``WrenchStamped`` in ``frame_id``; slots: the stamp, force and torque (6 float64)."""
    lay = CdrLayout()
    slots = [(lay.header(frame_id), _STAMP.size)]
    slots.append((lay.float64_slot(6), 48))
    return _Spliced(lay, slots)


def _float32_template(*runs: int) -> _Spliced:
    """A message of float32 fields only (``/pqm``, ``/detector``); one slot per run of ``runs``."""
    lay = CdrLayout()
    return _Spliced(lay, [(lay.float32_slot(n), 4 * n) for n in runs])


def _blend_template(n_bos: int) -> _Spliced:
    """The ``blendctl_msgs/msg/Blend`` of ``n_bos`` BOs; slots: w_BO, the current BO, E_tank and rho."""
    lay = CdrLayout()
    lay.uint32(n_bos)
    slots = [(lay.float32_slot(n_bos), 4 * n_bos)]
    slots.append((lay.uint32_slot(), 4))
    slots.append((lay.float32_slot(2), 8))
    return _Spliced(lay, slots)


def _cuts(sizes: Sequence[int], item_bytes: int) -> tuple[slice, ...]:
    """Byte slices of consecutive runs of ``sizes`` items of ``item_bytes`` each."""
    ends = np.cumsum([0, *sizes]) * item_bytes
    return tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(ends))


def string_message(text: str) -> bytes:
    """A ``std_msgs/msg/String`` message."""
    lay = CdrLayout()
    lay.string(text)
    return lay.template().tobytes()


def _xyzquat(position: F64, quat_wxyz: F64) -> F64:
    """(7,) translation and quaternion x, y, z, w, as ``geometry_msgs/Transform`` orders them."""
    w, x, y, z = quat_wxyz
    return np.array([*position, x, y, z, w], dtype=float)


@dataclass(frozen=True)
class _Link:
    parent: str
    child: str
    joint: int  # pinocchio joint whose liMi moves it; 0: fixed
    fixed: F64  # (7,) placement of a fixed link in its parent link


def _kinematic_tree(model: pin.Model) -> list[_Link]:
    """Each link of the URDF below the base, with its parent link, from pinocchio's frames."""
    frames = model.frames
    links: list[_Link] = []
    for i, f in enumerate(frames):
        if f.type != pin.FrameType.BODY or i == 0:
            continue
        parent = int(f.parentFrame)
        while parent and frames[parent].type != pin.FrameType.BODY:
            parent = int(frames[parent].parentFrame)
        if parent == 0:  # the root link (the base): placed in the world by the log
            continue
        if frames[int(f.parentFrame)].type == pin.FrameType.JOINT:  # the child link of a moving joint
            if not (f.placement.isIdentity() and frames[parent].placement.isIdentity()):
                raise ValueError(f"link {f.name!r}: frame off its joint, /tf would need its placement")
            links.append(_Link(frames[parent].name, f.name, int(f.parentJoint), np.zeros(7)))
        else:  # a fixed joint: constant placement of the child in the parent link
            rel = frames[parent].placement.actInv(f.placement)
            links.append(_Link(frames[parent].name, f.name, 0, pin.SE3ToXYZQUAT(rel)))
    return links


class FoxgloveViews:
    """Writes a trial's Foxglove topics into its run log, every :data:`VIEW_EVERY_N_STEPS` steps.

    Args:
        log: The trial's run log (its channels are registered here).
        world: The trial's true world (fixture pose, geometry, the robot base).
        dyn: The controller's dynamics: its pinocchio model and the URDF text it loaded.
        believed: The fixture pose the controller believes.
        thresholds: delta of each BO's learned detector (NaN for none), in BO order (one per
            BO: ``/blend`` carries as many weights).
        every_n_steps: Steps between two messages of a topic.
    """

    def __init__(
        self,
        log: RunLogWriter,
        world: World,
        dyn: PandaDynamics,
        believed: FixturePose,
        thresholds: Sequence[float],
        every_n_steps: int = VIEW_EVERY_N_STEPS,
    ) -> None:
        self._log = log
        self._world = world
        model = dyn.model
        urdf_xml = dyn.urdf_xml
        self._every = int(every_n_steps)
        self._origin_ns = log.log_time_origin_ns
        self._wait = 0  # steps until the next views: the first step has them
        self._fixture_body = world.model.body(world.fixture.frame_body).id
        base = model.frames[1].name  # the URDF's root link
        self._links = _kinematic_tree(model)
        pairs = [(WORLD_FRAME, base)] + [(link.parent, link.child) for link in self._links]
        pairs += [(WORLD_FRAME, FIXTURE_TRUE_FRAME), (WORLD_FRAME, FIXTURE_BELIEVED_FRAME)]
        self._tf = _tf_template(pairs)
        # /tf's slots: (stamp, pose) per transform; fixed links and the believed fixture written once
        self._poses = [b""] * len(pairs)
        for j, link in enumerate(self._links, start=1):
            if not link.joint:
                self._poses[j] = _POSE.pack(*link.fixed.tolist())
        believed_pose = _xyzquat(np.asarray(believed.position_m, dtype=float), believed.quaternion_wxyz())
        self._poses[-1] = _POSE.pack(*believed_pose.tolist())
        self._tf_slots = [b""] * (2 * len(pairs))
        self._mujoco_rows = ((0, world.model.body(base).id), (len(pairs) - 2, self._fixture_body))
        moving = [(j, link.joint) for j, link in enumerate(self._links, start=1) if link.joint]
        kinds = [model.joints[joint].shortname() for _, joint in moving]
        if not all(kind in _AXIS_OF for kind in kinds):  # the Panda's seven are all JointModelRZ
            raise ValueError(f"/tf places revolute joints about a frame axis only, got {kinds}")
        self._moving_rows = tuple(j for j, _ in moving)
        self._turns = _RevoluteTurns(
            np.array([pin.SE3ToXYZQUAT(model.jointPlacements[joint]) for _, joint in moving]),
            np.array([_AXIS_OF[kind] for kind in kinds]),
            np.array([model.joints[joint].idx_q for _, joint in moving], dtype=int),
        )
        n_bos = len(thresholds)
        self._joints = _joint_state_template(JOINT_NAMES)
        self._wrench = _wrench_template(WORLD_FRAME)
        self._pqm = _float32_template(len(PQM_NAMES))
        self._det = _float32_template(2, 1)  # y_hat and its moving average; delta
        self._blend = _blend_template(n_bos)
        # where the views' numbers sit in the /step row, and the byte runs of _write()'s two
        # gathers: q, q_dot, tau, the 3 wrenches; the PQMs, the detector, w_BO, the tank
        fields = step_fields(n_bos)
        starts = dict(zip(fields, step_starts(n_bos).tolist(), strict=True))
        f8 = ("q", "dq", "tau", "wrench_cmd", "wrench_ext_est", "wrench_true")
        f4 = ("pqm", "detector", "weights", "tank")
        self._f8_index = np.concatenate([np.arange(starts[f], starts[f] + fields[f]) for f in f8])
        self._f4_index = np.concatenate([np.arange(starts[f], starts[f] + fields[f]) for f in f4])
        self._q = slice(starts["q"], starts["q"] + fields["q"])
        self._active = starts["active_bo"]
        self._f8_cuts = _cuts([fields[f] for f in f8], 8)
        self._f4_cuts = _cuts([fields[f] for f in f4], 4)
        thresholds_f4 = np.asarray([*thresholds, math.nan], dtype=float).astype("<f4")  # last: the hold
        self._threshold_f4 = tuple(thresholds_f4[i : i + 1].tobytes() for i in range(n_bos + 1))
        self._active_u4 = tuple(_UINT32.pack(i) for i in range(n_bos + 1))

        ros = "ros2msg"
        self._ch_tf = log.add_channel("/tf", "tf2_msgs/msg/TFMessage", ros, Msgdefs.TF_MESSAGE, "cdr")
        self._ch_joints = log.add_channel(
            "/joint_states", "sensor_msgs/msg/JointState", ros, Msgdefs.JOINT_STATE, "cdr"
        )
        self._ch_wrench = [
            log.add_channel(
                f"/wrench/{name}", "geometry_msgs/msg/WrenchStamped", ros, Msgdefs.WRENCH_STAMPED, "cdr"
            )
            for name in ("commanded", "estimated", "true")
        ]
        self._ch_pqm = log.add_channel("/pqm", "blendctl_msgs/msg/Pqm", ros, Msgdefs.PQM, "cdr")
        self._ch_det = log.add_channel(
            "/detector", "blendctl_msgs/msg/Detector", ros, Msgdefs.DETECTOR, "cdr"
        )
        self._ch_blend = log.add_channel("/blend", "blendctl_msgs/msg/Blend", ros, Msgdefs.BLEND, "cdr")
        desc = log.add_channel("/robot_description", "std_msgs/msg/String", ros, Msgdefs.STRING, "cdr")
        urdf_logged = portable_urdf(urdf_xml)
        log.attach(URDF_ATTACHMENT, "application/xml", urdf_logged.encode())
        log.message(desc, 0.0, string_message(urdf_logged))
        scene_schema, scene = _scene(world, believed, urdf_xml)
        scene_ch = log.add_channel("/scene", "foxglove.SceneUpdate", "protobuf", scene_schema, "protobuf")
        log.message(scene_ch, 0.0, scene)

    def step(self, t_s: float, row: F64) -> None:
        """Log this step's views if one is due (the first step, then every ``every_n_steps``).

        Args:
            row: The step's ``/step`` row, float64 (:class:`~blendctl.step_record.StepRecord`).
        """
        if self._wait:  # the steps without views: one compare, one store
            self._wait -= 1
            return
        self._wait = self._every - 1
        self._write(t_s, row)

    def _write(self, t_s: float, row: F64) -> None:
        """This step's message on every topic, in one order (the log's bytes depend on it)."""
        t_ns = self._origin_ns + round(t_s * 1e9)  # log time, which the stamps carry too
        stamp = _STAMP.pack(*divmod(t_ns, 1_000_000_000))
        # every number of the views as bytes, one gather per type; the messages slice them
        f8 = row.take(self._f8_index).astype("<f8", copy=False).tobytes()
        q, dq, tau, *wrenches = map(f8.__getitem__, self._f8_cuts)
        f4 = row.take(self._f4_index).astype("<f4").tobytes()
        pqm, detector, weights, tank = map(f4.__getitem__, self._f4_cuts)
        active = int(row[self._active])
        message = self._log.message_ns
        message(self._ch_tf, t_ns, self._tf.join(self._tf_values(stamp, row[self._q])))
        message(self._ch_joints, t_ns, self._joints.join((stamp, q, dq, tau)))
        for ch, wrench in zip(self._ch_wrench, wrenches, strict=True):
            message(ch, t_ns, self._wrench.join((stamp, wrench)))
        message(self._ch_pqm, t_ns, self._pqm.join((pqm,)))
        message(self._ch_det, t_ns, self._det.join((detector, self._threshold_f4[active])))
        message(self._ch_blend, t_ns, self._blend.join((weights, self._active_u4[active], tank)))

    def _tf_values(self, stamp: bytes, q: F64) -> list[bytes]:
        """The ``/tf`` slots: the joints' placements at ``q``, MuJoCo's base and fixture, all stamped."""
        poses, mj = self._poses, self._world.data
        for row, pose in zip(self._moving_rows, self._turns.poses(q), strict=True):
            poses[row] = pose
        for row, body in self._mujoco_rows:
            x, y, z = mj.xpos[body].tolist()
            w, qx, qy, qz = mj.xquat[body].tolist()  # MuJoCo's w, x, y, z -> x, y, z, w
            poses[row] = _POSE.pack(x, y, z, qx, qy, qz, w)
        slots = self._tf_slots
        slots[0::2] = (stamp,) * len(poses)
        slots[1::2] = poses
        return slots


_AXIS_OF = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


class _RevoluteTurns:
    """liMi of revolute joints: each joint's placement M_j times a turn by q_j about its axis.

    The translation is M_j's (a turn about the joint's own origin moves nothing there); the
    rotation is the quaternion product q(M_j) * (sin(q_j/2) e_axis, cos(q_j/2)), in x, y, z, w.
    The placements are taken apart once; per call numpy computes the sines and cosines and plain
    float arithmetic the products (a handful of joints: cheaper than numpy calls on tiny arrays,
    and IEEE float64 either way).

    Args:
        placements: (n, 7) M_j: translation [m], quaternion x, y, z, w.
        axes: (n,) axis of each turn in M_j's frame: 0, 1, 2 for x, y, z.
        q_index: (n,) index of each joint's angle in q.
    """

    def __init__(self, placements: F64, axes: np.ndarray, q_index: np.ndarray) -> None:
        self._q_index = np.asarray(q_index, dtype=int)
        joints: list[tuple[float, ...]] = []
        ks: list[int] = []
        for (tx, ty, tz, *v, w), k in zip(
            np.asarray(placements, dtype=float).tolist(), axes.tolist(), strict=True
        ):
            a, b = (k + 1) % 3, (k + 2) % 3
            vxe = [0.0, 0.0, 0.0]
            vxe[a], vxe[b] = v[b], -v[a]  # v x e_k = v_b e_a - v_a e_b for (k, a, b) cyclic
            joints.append((tx, ty, tz, *v, w, *vxe, v[k]))
            ks.append(int(k))
        self._joints = tuple(zip(joints, ks, strict=True))

    def poses(self, q: F64) -> list[bytes]:
        """Each joint's liMi at the angles of ``q`` [rad], as a 7-float64 ``geometry_msgs/Transform``."""
        half = 0.5 * q[self._q_index]
        out = []
        for ((tx, ty, tz, vx, vy, vz, w, ex, ey, ez, vk), k), s, c in zip(
            self._joints, np.sin(half).tolist(), np.cos(half).tolist(), strict=True
        ):
            # (v, w) * (s e, c) = (w s e + c v + s v x e, w c - s v.e), e the unit axis
            xyz = [c * vx + s * ex, c * vy + s * ey, c * vz + s * ez]
            xyz[k] += w * s
            out.append(_POSE.pack(tx, ty, tz, *xyz, w * c - s * vk))
        return out


def tip_frame_chain(links: Sequence[tuple[str, str]]) -> list[str]:
    """Frame ids from the world to the tool tip through ``links`` (parent, child) pairs."""
    parent_of = {child: parent for parent, child in links}
    chain = [TIP_FRAME]
    while chain[-1] in parent_of:
        chain.append(parent_of[chain[-1]])
    return chain[::-1]


_GEOM_TYPES = mujoco.mjtGeom


@dataclass(frozen=True)
class LinkMesh:
    """One mesh of a URDF link: its file and where it sits in the link's frame."""

    link: str
    """The link, whose frame ``/tf`` places."""
    path: str
    """The mesh file, as the URDF names it."""
    position_m: tuple[float, float, float]
    """The mesh's origin in the link's frame [m]."""
    quaternion_xyzw: tuple[float, float, float, float]
    """The mesh's orientation in the link's frame."""
    scale: tuple[float, float, float]
    """The mesh's scale along its axes [-]."""


def link_meshes(urdf_xml: str, element: str = ARM_MESH_ELEMENT) -> list[LinkMesh]:
    """Every ``<element>`` mesh of the links of ``urdf_xml`` (``visual`` or ``collision``), in order."""
    out = []
    for link in ET.fromstring(urdf_xml).iter("link"):
        for part in link.findall(element):
            mesh = part.find("geometry/mesh")
            if mesh is None:
                continue
            origin = part.find("origin")
            xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
            rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
            x, y, z, w = pin.Quaternion(pin.rpy.rpyToMatrix(*rpy)).coeffs().tolist()
            sx, sy, sz = (float(v) for v in mesh.get("scale", "1 1 1").split())
            out.append(
                LinkMesh(
                    str(link.get("name")),
                    str(mesh.get("filename")),
                    (xyz[0], xyz[1], xyz[2]),
                    (x, y, z, w),
                    (sx, sy, sz),
                )
            )
    return out


_STL_TRIANGLE = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
"""One triangle of a binary STL: its normal, its three corners [m] and a 2-byte attribute."""


def stl_triangles(path: str) -> np.ndarray:
    """(n, 3, 3) float32 corners of the triangles of the binary STL at ``path`` [m].

    Raises:
        ValueError: The file is not a binary STL (80-byte header, uint32 n, n 50-byte triangles).
    """
    raw = Path(path).read_bytes()
    n = struct.unpack_from("<I", raw, 80)[0] if len(raw) >= 84 else -1
    if n < 0 or len(raw) != 84 + _STL_TRIANGLE.itemsize * n:
        raise ValueError(f"{path}: not a binary STL ({len(raw)} bytes)")
    return np.frombuffer(raw, dtype=_STL_TRIANGLE, count=n, offset=84)["vertices"]


_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""A turn of -90 deg about x, (x, y, z) -> (x, z, -y): a z-up mesh in glTF's y-up convention
(Foxglove, like any glTF viewer of a z-up world, turns it back by +90 deg about x)."""


def vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 3) unit normal of each vertex: the sum of its triangles' area-weighted normals, normed.

    Args:
        positions: (n, 3) vertices [m].
        triangles: (m, 3) vertex indices of each triangle, counter-clockwise seen from outside.
    """
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)  # twice the area, along the outward normal
    summed = np.zeros_like(positions, dtype=float)
    for k in range(3):
        np.add.at(summed, triangles[:, k], face)
    norm = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.divide(summed, norm, out=np.tile([0.0, 0.0, 1.0], (len(positions), 1)), where=norm > 0)


@functools.cache
def glb_mesh(path: str) -> bytes:
    """The binary STL at ``path`` as glTF binary: shared vertices turned to glTF's y-up, with smooth
    normals (:func:`vertex_normals`: a viewer that replaces the materials, as Foxglove does for a
    chosen colour, shades by them).

    pygltflib writes the container (chunks, alignment, accessors); trimesh would read and write
    both formats too, but its import alone costs a run about 1.5 s (scipy).
    """
    import pygltflib as gl

    corners = stl_triangles(path).reshape(-1, 3)
    vertices, index = np.unique(corners, axis=0, return_inverse=True)
    triangles = index.reshape(-1, 3)
    turned = vertices.astype(float) @ _Z_UP_TO_Y_UP.T
    positions = np.ascontiguousarray(turned.astype("<f4"))
    normals = np.ascontiguousarray(vertex_normals(turned, triangles).astype("<f4"))
    indices = triangles.reshape(-1).astype("<u4")
    arrays = (indices, positions, normals)
    offsets = np.cumsum([0, *(a.nbytes for a in arrays)]).tolist()  # every array 4-byte aligned
    views = [
        gl.BufferView(buffer=0, byteOffset=offsets[i], byteLength=a.nbytes, target=target)
        for i, (a, target) in enumerate(
            zip(arrays, (gl.ELEMENT_ARRAY_BUFFER, gl.ARRAY_BUFFER, gl.ARRAY_BUFFER), strict=True)
        )
    ]
    gltf = gl.GLTF2(
        scene=0,
        scenes=[gl.Scene(nodes=[0])],
        nodes=[gl.Node(mesh=0)],
        meshes=[
            gl.Mesh(primitives=[gl.Primitive(attributes=gl.Attributes(POSITION=1, NORMAL=2), indices=0)])
        ],
        accessors=[
            gl.Accessor(
                bufferView=0,
                componentType=gl.UNSIGNED_INT,
                count=indices.size,
                type=gl.SCALAR,
                max=[int(indices.max())],
                min=[int(indices.min())],
            ),
            gl.Accessor(
                bufferView=1,
                componentType=gl.FLOAT,
                count=len(positions),
                type=gl.VEC3,
                max=positions.max(axis=0).tolist(),
                min=positions.min(axis=0).tolist(),
            ),
            gl.Accessor(bufferView=2, componentType=gl.FLOAT, count=len(normals), type=gl.VEC3),
        ],
        bufferViews=views,
        buffers=[gl.Buffer(byteLength=offsets[-1])],
    )
    gltf.set_binary_blob(b"".join(a.tobytes() for a in arrays))
    return b"".join(gltf.save_to_bytes())


def _arm_entities(update: Any, urdf_xml: str) -> None:
    """One entity per link of ``urdf_xml`` with meshes, in its frame: the meshes as glTF binary."""
    by_link: dict[str, list[LinkMesh]] = {}
    for mesh in link_meshes(urdf_xml):
        by_link.setdefault(mesh.link, []).append(mesh)
    for link, meshes in by_link.items():
        entity = update.entities.add()
        entity.id, entity.frame_id, entity.frame_locked = f"arm/{link}", link, True
        entity.metadata.add(key="what", value=f"the {ARM_MESH_ELEMENT} meshes of the URDF link {link}")
        for mesh in meshes:
            model = entity.models.add()
            pose = model.pose
            pose.position.x, pose.position.y, pose.position.z = mesh.position_m
            o = pose.orientation
            o.x, o.y, o.z, o.w = mesh.quaternion_xyzw
            model.scale.x, model.scale.y, model.scale.z = mesh.scale
            model.color.r, model.color.g, model.color.b, model.color.a = ARM_RGBA
            model.override_color = True
            model.media_type = ARM_MEDIA_TYPE
            model.data = glb_mesh(mesh.path)


def _scene(world: World, believed: FixturePose, urdf_xml: str) -> tuple[str | bytes, bytes]:
    """The ``/scene`` schema (a protobuf FileDescriptorSet) and its one ``SceneUpdate``.

    Entities: the arm's links (``urdf_xml``'s meshes, read from the files it names); the fixture
    at its true frame and, translucent, at the believed one; the geoms of the fixture that stand
    on the world (pedestals) in the world; the tool at its tip. All ``frame_locked``, so they move
    with their frames (the links, a shifted fixture, the tool on the arm).
    """
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.schema import build_file_descriptor_set

    model = world.model
    data = mujoco.MjData(model)  # a fresh copy at qpos0: geoms relative to their frames
    mujoco.mj_kinematics(model, data)
    frame_body = model.body(world.fixture.frame_body).id
    tip_body = world.tip_body_id

    def below(body: int, root: int) -> bool:
        while body != root and body != 0:
            body = int(model.body_parentid[body])
        return body == root

    fixture = [g for g in sorted(world.fixture_geom_ids) if below(int(model.geom_bodyid[g]), frame_body)]
    standing = [g for g in sorted(world.fixture_geom_ids) if g not in fixture]
    tool = sorted(world.tool_geom_ids)
    update = SceneUpdate()
    _arm_entities(update, urdf_xml)
    for entity_id, frame, body, geoms, alpha in (
        ("fixture", FIXTURE_TRUE_FRAME, frame_body, fixture, 1.0),
        ("fixture_believed", FIXTURE_BELIEVED_FRAME, frame_body, fixture, 0.25),
        ("fixture_stand", WORLD_FRAME, 0, standing, 1.0),
        ("tool", TIP_FRAME, tip_body, tool, 1.0),
    ):
        entity = update.entities.add()
        entity.id, entity.frame_id, entity.frame_locked = entity_id, frame, True
        entity.metadata.add(key="what", value=f"{len(geoms)} MuJoCo geoms of the {entity_id.split('_')[0]}")
        to_frame = _inverse(data.xpos[body], data.xmat[body].reshape(3, 3))
        for g in geoms:
            _add_primitive(entity, model, data, g, to_frame, alpha)
    return build_file_descriptor_set(SceneUpdate).SerializeToString(), update.SerializeToString()


def _inverse(p: F64, r: F64) -> tuple[F64, F64]:
    return -r.T @ p, r.T


def _add_primitive(
    entity: Any, model: mujoco.MjModel, data: mujoco.MjData, g: int, to_frame: tuple[F64, F64], alpha: float
) -> None:
    """One MuJoCo geom as a Foxglove primitive of ``entity``, posed in the entity's frame."""
    p0, r0 = to_frame
    pos = r0 @ data.geom_xpos[g] + p0
    rot = r0 @ data.geom_xmat[g].reshape(3, 3)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.ravel())
    size = model.geom_size[g]
    kind = int(model.geom_type[g])
    if kind == _GEOM_TYPES.mjGEOM_BOX:
        prim, dims = entity.cubes.add(), 2 * size
    elif kind in (_GEOM_TYPES.mjGEOM_CYLINDER, _GEOM_TYPES.mjGEOM_CAPSULE):
        length = 2 * size[1] + (2 * size[0] if kind == _GEOM_TYPES.mjGEOM_CAPSULE else 0.0)
        prim, dims = entity.cylinders.add(), np.array([2 * size[0], 2 * size[0], length])
        prim.bottom_scale = prim.top_scale = 1.0
    elif kind in (_GEOM_TYPES.mjGEOM_SPHERE, _GEOM_TYPES.mjGEOM_ELLIPSOID):
        prim = entity.spheres.add()
        dims = 2 * (size if kind == _GEOM_TYPES.mjGEOM_ELLIPSOID else np.full(3, size[0]))
    elif kind == _GEOM_TYPES.mjGEOM_MESH:  # its bounding box, centred where MuJoCo puts it
        aabb = model.geom_aabb[g]
        pos = pos + rot @ aabb[:3]
        prim, dims = entity.cubes.add(), 2 * aabb[3:]
    else:  # planes, height fields: not part of a fixture or tool
        return
    prim.pose.position.x, prim.pose.position.y, prim.pose.position.z = (float(v) for v in pos)
    o = prim.pose.orientation
    o.w, o.x, o.y, o.z = (float(v) for v in quat)
    prim.size.x, prim.size.y, prim.size.z = (float(v) for v in dims)
    rgba = model.geom_rgba[g]
    prim.color.r, prim.color.g, prim.color.b = (float(v) for v in rgba[:3])
    prim.color.a = float(rgba[3]) * alpha
