"""Foxglove layouts of the shipped processes: one per recipe, its plots drawing one line per BO.

``docs/foxglove/<process>.json`` is :func:`layout` of that recipe; ``tests/test_foxglove.py``
fails where a committed layout is not what this module writes. After changing a recipe's BOs or
this module, regenerate them with::

    python -m blendctl.foxglove_layout

Panels: the 3D view (``/tf``'s frames and ``/scene``: the arm's embedded meshes, the fixture, its
ghost where the controller believes it, the tool), the blend weights w_BO (16)-(19) with one line
per BO named by its label, the energy tank (25)-(27), the detector against delta, f_ext against
the true and the commanded force, the ``/log`` events in Foxglove's Log panel and ``/events`` as
raw JSON. The URDF layer is left out: ``/robot_description`` names its meshes by ``package://``
names, which Foxglove cannot fetch outside ROS, and ``/scene`` draws the arm anywhere.
Imports nothing heavy (no mujoco, no pinocchio).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from blendctl.recipe import parse_recipe, recipes_dir
from blendctl.runlog import EVENTS_TOPIC, LOG_TOPIC

__all__ = ["layout", "layout_text", "main", "shipped_layouts"]

DOCS_DIR = Path(__file__).resolve().parent.parent / "docs" / "foxglove"
"""Where the repository keeps the layouts (``docs/foxglove``)."""


def _plot(title: str, lines: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """A Plot panel of ``(message path, label)`` lines against log time."""
    return {
        "title": title,
        "paths": [
            {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label}
            for path, label in lines
        ],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }


def _three_d() -> dict[str, Any]:
    """The 3D panel: the grid, ``/tf``'s frames and ``/scene``, seen from the front right."""
    return {
        "cameraState": {
            "distance": 1.6,
            "perspective": True,
            "phi": 60,
            "thetaOffset": 45,
            "targetOffset": [0.4, 0, 0.2],
            "target": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1],
            "fovy": 45,
            "near": 0.01,
            "far": 100,
        },
        "followMode": "follow-none",
        "followTf": "world",
        "scene": {"transforms": {"labelSize": 0.02, "axisScale": 0.05}},
        "transforms": {},
        "topics": {"/scene": {"visible": True}, "/robot_description": {"visible": False}},
        "layers": {
            "grid": {
                "visible": True,
                "layerId": "foxglove.Grid",
                "frameId": "world",
                "size": 2,
                "divisions": 20,
                "position": [0, 0, 0],
                "rotation": [0, 0, 0],
                "order": 1,
            }
        },
    }


def layout(bo_labels: Sequence[str]) -> dict[str, Any]:
    """The Foxglove layout of a process whose BOs are ``bo_labels``, in recipe order."""
    weights = [(f"/blend.weights[{i}]", f"w {i} {label}") for i, label in enumerate(bo_labels)]
    panels = {
        "3D!blendctl": _three_d(),
        "Plot!weights": _plot("blend weights w_BO (16)-(19)", weights),
        "Plot!tank": _plot(
            "energy tank (25)-(27)", [("/blend.tank_energy_j", "E_tank [J]"), ("/blend.valve", "valve rho")]
        ),
        "Plot!detector": _plot(
            "detector against delta (Table II)",
            [
                ("/detector.y_hat", "y_hat"),
                ("/detector.moving_average", "moving average"),
                ("/detector.threshold", "delta"),
            ],
        ),
        "Plot!fext": _plot(
            "f_ext estimate and true contact force [N]",
            [
                *((f"/wrench/estimated.wrench.force.{a}", f"f_ext {a}") for a in "xyz"),
                ("/wrench/true.wrench.force.z", "true z"),
                ("/wrench/commanded.wrench.force.z", "commanded z"),
            ],
        ),
        "RosOut!log": {"searchTerms": [], "minLogLevel": 1, "topicToRender": LOG_TOPIC},
        "RawMessages!events": {
            "topicPath": EVENTS_TOPIC,
            "diffEnabled": False,
            "diffMethod": "custom",
            "diffTopicPath": "",
            "showFullMessageForDiff": False,
            "expansion": "all",
        },
    }
    events = {
        "direction": "row",
        "first": "RosOut!log",
        "second": "RawMessages!events",
        "splitPercentage": 50,
    }
    plots = {
        "direction": "column",
        "first": {
            "direction": "column",
            "first": "Plot!weights",
            "second": "Plot!tank",
            "splitPercentage": 50,
        },
        "second": {
            "direction": "column",
            "first": {
                "direction": "column",
                "first": "Plot!detector",
                "second": "Plot!fext",
                "splitPercentage": 50,
            },
            "second": events,
            "splitPercentage": 65,
        },
        "splitPercentage": 40,
    }
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {"direction": "row", "splitPercentage": 50, "first": "3D!blendctl", "second": plots},
    }


def layout_text(bo_labels: Sequence[str]) -> str:
    """:func:`layout` as the file's text (two-space JSON, a final newline)."""
    return json.dumps(layout(bo_labels), indent=2) + "\n"


def shipped_layouts() -> dict[str, str]:
    """File name (``usb.json``) to :func:`layout_text` for every shipped recipe."""
    out = {}
    for path in sorted(recipes_dir().glob("*.yaml")):
        recipe = parse_recipe(path.read_text(encoding="utf-8"), path.name)
        out[f"{path.stem}.json"] = layout_text([bo.label for bo in recipe.bos])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Write :func:`shipped_layouts` into ``argv[0]`` (default: the repository's ``docs/foxglove``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    folder = Path(args[0]) if args else DOCS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in shipped_layouts().items():
        (folder / name).write_text(text, encoding="utf-8")
        print(folder / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
