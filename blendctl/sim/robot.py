"""The Franka Panda of ``example-robot-data``, as one URDF text for pinocchio and MuJoCo.

Both simulators load the *same* string, so kinematics and inertia agree to round-off:

* the gripper (hand, fingers, TCP link) is removed in the text, because the tool is rigid
  on the flange and the finger mimic pair would otherwise be a soft equality in MuJoCo and
  be ignored by pinocchio;
* a ``tool`` link carrying the tool's inertia and a massless ``tool_tip`` link are appended
  on ``panda_link8`` (the flange);
* ``package://`` mesh paths are rewritten to the installed files (MuJoCo reads the collision
  meshes), and a ``<mujoco>`` block keeps the frames (``fusestatic="false"``) and drops visual
  geoms. :func:`portable_urdf` writes them back as ``package://`` names for a log, which must
  not name the files of the machine that wrote it.

The URDF joint damping (0.003) is dropped in MuJoCo so the only joint torques are the
motors, gravity, Coriolis and contacts; this is what the torque-based f_ext observer models.
"""

from __future__ import annotations

import functools
import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path

from blendctl.errors import ModelError
from blendctl.sim.tools import Tool

JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FLANGE_LINK = "panda_link8"
TOOL_LINK = "tool"
TIP_FRAME = "tool_tip"
# Franka Panda joint torque limits [Nm] (URDF <limit effort>).
TORQUE_LIMITS_NM = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
_GRIPPER_LINKS = {"panda_hand", "panda_hand_tcp", "panda_leftfinger", "panda_rightfinger"}


@functools.cache
def panda_urdf_path() -> Path:
    """Path of ``panda.urdf`` inside the installed ``example-robot-data`` package."""
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError as exc:
        raise ModelError("example-robot-data is not installed (pip install example-robot-data)") from exc
    for f in files:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            return Path(str(f.locate())).resolve()
    raise ModelError("example-robot-data is installed but ships no panda_description/urdf/panda.urdf")


PACKAGE_SCHEME = "package://"
"""How the URDF of ``example-robot-data`` names its meshes: ``package://example-robot-data/...``."""


def _package_root(urdf: Path) -> Path:
    # package://example-robot-data/robots/... -> <share>/example-robot-data/robots/...
    return urdf.parents[4]


def portable_urdf(urdf_xml: str) -> str:
    """``urdf_xml`` (:func:`panda_urdf_with_tool`) with its mesh paths as ``package://`` names again.

    A ROS tool resolves them where ``example-robot-data`` is on its package path; pinocchio's
    ``buildModelFromXML`` needs no mesh at all.
    """
    share = str(_package_root(panda_urdf_path())) + "/"
    root = ET.fromstring(urdf_xml)
    for mesh in root.iter("mesh"):
        fname = mesh.get("filename", "")
        if fname.startswith(share):
            mesh.set("filename", PACKAGE_SCHEME + fname.removeprefix(share))
    return ET.tostring(root, encoding="unicode")


def panda_urdf_with_tool(tool: Tool, drawable: bool = False) -> str:
    """The Panda URDF without gripper and with ``tool`` on the flange, as XML text.

    Args:
        tool: The tool on the flange.
        drawable: Keep the links' collision meshes through MuJoCo's compile, to be drawn
            (``blendctl render``): the scene makes the links non-colliding, which
            ``discardvisual`` would discard. The ``<visual>`` meshes go instead (COLLADA, which
            MuJoCo does not load). Links, joints and inertials are the same text either way.
    """
    urdf = panda_urdf_path()
    root = ET.parse(urdf).getroot()
    if drawable:
        for link in root.findall("link"):
            for visual in link.findall("visual"):
                link.remove(visual)
    for link in [e for e in root.findall("link") if e.get("name") in _GRIPPER_LINKS]:
        root.remove(link)
    for joint in root.findall("joint"):
        child = joint.find("child")
        if child is not None and child.get("link") in _GRIPPER_LINKS:
            root.remove(joint)
    for joint in root.findall("joint"):
        dyn = joint.find("dynamics")
        if dyn is not None:
            joint.remove(dyn)
    share = _package_root(urdf)
    for mesh in root.iter("mesh"):
        fname = mesh.get("filename", "")
        if fname.startswith(PACKAGE_SCHEME):
            mesh.set("filename", str(share / fname.removeprefix(PACKAGE_SCHEME)))

    ixx, iyy, izz = tool.inertia_about_com()
    com = " ".join(repr(float(c)) for c in tool.com_in_flange_m)
    tool_link = ET.SubElement(root, "link", name=TOOL_LINK)
    inertial = ET.SubElement(tool_link, "inertial")
    ET.SubElement(inertial, "origin", xyz=com, rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(tool.mass_kg))
    ET.SubElement(inertial, "inertia", ixx=repr(ixx), iyy=repr(iyy), izz=repr(izz), ixy="0", ixz="0", iyz="0")
    j = ET.SubElement(root, "joint", name="tool_mount", type="fixed")
    ET.SubElement(j, "parent", link=FLANGE_LINK)
    ET.SubElement(j, "child", link=TOOL_LINK)
    ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
    tip = ET.SubElement(root, "link", name=TIP_FRAME)
    tip_inertial = ET.SubElement(tip, "inertial")
    ET.SubElement(tip_inertial, "mass", value="0")
    ET.SubElement(tip_inertial, "inertia", ixx="0", iyy="0", izz="0", ixy="0", ixz="0", iyz="0")
    jt = ET.SubElement(root, "joint", name="tool_tip_joint", type="fixed")
    ET.SubElement(jt, "parent", link=TOOL_LINK)
    ET.SubElement(jt, "child", link=TIP_FRAME)
    ET.SubElement(jt, "origin", xyz=f"0 0 {tool.length_m!r}", rpy="0 0 0")

    mj = ET.SubElement(root, "mujoco")
    discard = "false" if drawable else "true"
    ET.SubElement(mj, "compiler", discardvisual=discard, fusestatic="false", strippath="false")
    return ET.tostring(root, encoding="unicode")
