"""Process recipes: the pydantic models that are the one source of truth for a process.

A recipe names a tool and a fixture, where the fixture may stand (execution positions A and
B of the paper, training positions that differ from both), and the ordered basic operations
(BOs) of Table I with their UFIC gains, references and termination. Everything is checked
at load time (``extra="forbid"``, cross-field validators), so a recipe that loads is a
recipe that can run.

This module imports nothing heavy: ``blendctl validate`` never touches MuJoCo or torch.
"""

from __future__ import annotations

import datetime
import difflib
import json
import math
import types
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from blendctl.errors import RecipeError

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]

BO_KINDS = (
    "move_to_pose",
    "establish_contact",
    "find_socket",
    "find_hole",
    "find_screw",
    "insert",
    "screw",
    "plug",
    "unplug",
)
"""The nine BOs of Table I, in the table's order."""

MODEL_FOR_KIND: dict[str, str | None] = {
    "move_to_pose": None,
    "establish_contact": "establish_contact",
    "find_socket": "find_socket",
    "find_hole": "find_hole",
    # The paper could not learn screw-head alignment (Sec. IV.C): no Table II model.
    "find_screw": None,
    "insert": "insert",
    "screw": "screw_driving",
    "plug": "plug",
    "unplug": None,
}
"""Table II model each BO kind is decided by (``None``: the BO ends on a recipe condition)."""


class _Strict(BaseModel):
    # NaN and inf are never a meaningful gain, threshold or duration.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _field_error(field: str, reason: str) -> PydanticCustomError:
    """A cross-field error that names the sub-field at fault.

    Args:
        field: Dotted path relative to the model that raises it (``termination.learned.model``);
            :func:`parse_recipe` appends it to the error's location.
        reason: What is wrong, in words.
    """
    return PydanticCustomError("recipe_field", "{field}: {reason}", {"field": field, "reason": reason})


def _positive(values: tuple[float, ...], what: str, allow_zero: bool = True) -> None:
    for v in values:
        if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
            raise ValueError(
                f"{what} must be {'non-negative' if allow_zero else 'positive'} and finite, got {v}"
            )


class Gains(_Strict):
    """UFIC gains of one BO: impedance (4) and force control (5)."""

    stiffness: Vec6 = Field(
        description="Diagonal of K_C: translational [N/m] x, y, z, then rotational [Nm/rad] about x, y, z."
    )
    damping: Literal["critical"] | Vec6 = Field(
        "critical",
        description="D_C: 'critical' for D_ii = 2 zeta sqrt(Lambda_ii K_ii) per axis, or an explicit "
        "diagonal [Ns/m, Nms/rad].",
    )
    damping_ratio: float = Field(1.0, gt=0, le=5, description="zeta of critical damping [-].")
    min_damping: Vec6 = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        description="Floor on each D_ii [Ns/m, Nms/rad], for axes whose stiffness is zero.",
    )
    force_p: float = Field(0.5, ge=0, description="K_p of (5), times the identity [-].")
    force_i: float = Field(0.5, ge=0, description="K_i of (5), times the identity [1/s].")
    force_integral_limit: float = Field(
        20.0, gt=0, description="Anti-windup bound on |K_i * integral of the force error| per axis [N, Nm]."
    )

    @field_validator("stiffness")
    @classmethod
    def _stiffness_non_negative(cls, v: Vec6) -> Vec6:
        _positive(v, "stiffness")
        return v

    @field_validator("damping")
    @classmethod
    def _damping_non_negative(cls, v: Literal["critical"] | Vec6) -> Literal["critical"] | Vec6:
        if not isinstance(v, str):
            _positive(v, "damping")
        return v

    @field_validator("min_damping")
    @classmethod
    def _min_damping_non_negative(cls, v: Vec6) -> Vec6:
        _positive(v, "min_damping")
        return v


class LearnedTermination(_Strict):
    """Table II: BiLSTM model, threshold delta and moving-average size k."""

    model: str = Field(description="Table II model name, e.g. 'establish_contact'.")
    threshold: float = Field(description="delta in (0, 1): switch when the moving average exceeds it [-].")
    moving_average: int = Field(ge=1, description="k: number of recent detector outputs averaged [-].")

    @field_validator("threshold")
    @classmethod
    def _in_unit_interval(cls, v: float) -> float:
        if not 0.0 < v < 1.0:
            raise ValueError(f"threshold must lie in (0, 1), got {v}")
        return v


Axis = Literal["x", "y", "z", "xy", "xyz"]


class PositionThreshold(_Strict):
    """Baseline switching condition: a tool-tip coordinate crosses a threshold (hard switch)."""

    axis: Axis = Field(description="Coordinates compared; 'xy'/'xyz' compare the Euclidean norm.")
    relative_to: Literal["position", "target"] = Field(
        "position",
        description="Origin of the comparison: the believed execution position, or this BO's own target.",
    )
    op: Literal["below", "above"] = Field(description="Switch when the coordinate is below/above value_m.")
    value_m: float = Field(description="Threshold [m] (signed for single axes, a norm for 'xy'/'xyz').")


class PoseReached(_Strict):
    """Recipe condition for BOs without a model: the tool tip has arrived at the BO's target."""

    kind: Literal["pose_reached"] = "pose_reached"
    tolerance_m: float = Field(
        0.002,
        gt=0,
        description="Position error bound [m]: the 3D distance, or the xy one with tolerance_z_m.",
    )
    tolerance_z_m: float | None = Field(
        None,
        gt=0,
        description="Separate bound on the height error [m] (None: tolerance_m bounds the 3D distance). "
        "For BOs whose next step needs lateral precision but tolerates the height sag of a tool-load "
        "model error.",
    )
    tolerance_rad: float = Field(0.05, gt=0, description="Orientation error bound [rad].")
    max_speed_m_s: float = Field(0.01, gt=0, description="Tool-tip speed bound [m/s].")


class RisenAbove(_Strict):
    """Recipe condition: the tool tip is higher than ``height_m`` above the execution position."""

    kind: Literal["risen_above"] = "risen_above"
    height_m: float = Field(gt=0, description="Height above the believed position [m].")


class Settled(_Strict):
    """Recipe condition: the BO has run ``duration_s`` and the tool tip speed is below a bound."""

    kind: Literal["settled"] = "settled"
    duration_s: float = Field(gt=0, description="Minimum time in the BO [s].")
    max_speed_m_s: float = Field(0.005, gt=0, description="Tool-tip speed bound [m/s].")


Condition = Annotated[PoseReached | RisenAbove | Settled, Field(discriminator="kind")]


class Termination(_Strict):
    """When a BO is done, for each switching method."""

    learned: LearnedTermination | None = Field(
        None, description="Table II model (required for kinds that have one, forbidden otherwise)."
    )
    condition: Condition | None = Field(
        None, description="Recipe condition for kinds without a Table II model."
    )
    baseline: PositionThreshold | None = Field(
        None, description="The paper's baseline: position threshold, hard switch."
    )


class _BOBase(_Strict):
    name: str | None = Field(None, description="Label shown in logs; defaults to the kind.")
    gains: Gains = Field(description="UFIC gains (Table I).")
    termination: Termination = Field(default_factory=Termination, description="When the BO is done.")
    timeout_s: float = Field(gt=0, description="The run fails if the BO has not ended after this [s].")

    @model_validator(mode="after")
    def _termination_fits_kind(self) -> _BOBase:
        # Table II decides which kinds end on a learned model; the others need a recipe condition.
        kind = self.kind  # type: ignore[attr-defined]
        model = MODEL_FOR_KIND[kind]
        term = self.termination
        with_model = ", ".join(k for k, m in MODEL_FOR_KIND.items() if m is not None)
        if model is None:
            if term.learned is not None:
                raise _field_error(
                    "termination.learned",
                    f"kind {kind!r} has no Table II model (only {with_model} have one); remove "
                    "termination.learned and end the BO with termination.condition",
                )
            if term.condition is None:
                raise _field_error(
                    "termination.condition",
                    f"kind {kind!r} has no Table II model, so it needs termination.condition "
                    "(kind: pose_reached, risen_above or settled)",
                )
        elif term.learned is None:
            raise _field_error(
                "termination.learned",
                f"kind {kind!r} ends on its Table II model: add termination.learned with "
                f"model: {model}, threshold and moving_average",
            )
        elif term.learned.model != model:
            raise _field_error(
                "termination.learned.model",
                f"model {term.learned.model!r} does not exist for kind {kind!r}; "
                f"its Table II model is {model!r}",
            )
        elif term.baseline is None:
            raise _field_error(
                "termination.baseline",
                f"kind {kind!r} ends on a learned model, so the position-threshold baseline needs "
                "termination.baseline (axis, relative_to, op, value_m) to end it",
            )
        return self

    @property
    def label(self) -> str:
        """Name used in logs and tables."""
        return self.name or self.kind  # type: ignore[attr-defined]


class MoveToPose(_BOBase):
    """BO1: smoothly reach a pose above the execution position (minimum-jerk reference)."""

    kind: Literal["move_to_pose"]
    offset_m: Vec3 = Field(description="Target relative to the execution position, base frame [m].")
    duration_s: float = Field(gt=0, description="Duration of the minimum-jerk trajectory [s].")


class EstablishContact(_BOBase):
    """BO2: advance along -z until the surface pushes back."""

    kind: Literal["establish_contact"]
    approach_speed_m_s: float = Field(gt=0, description="Speed of the descending pose reference [m/s].")
    max_travel_m: float = Field(gt=0, description="The reference stops this far below its start [m].")


class _SpiralSearch(_BOBase):
    force_n: float = Field(gt=0, description="Pressing force along -z during the search [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pressing force [s].")
    pitch_m: float = Field(gt=0, description="Radial growth of the Archimedean spiral per turn [m].")
    speed_m_s: float = Field(gt=0, description="Tangential speed of the spiral reference [m/s].")
    max_radius_m: float = Field(gt=0, description="The spiral stops growing at this radius [m].")


class FindSocket(_SpiralSearch):
    """BO3: spiral search under contact for the USB socket."""

    kind: Literal["find_socket"]


class FindHole(_SpiralSearch):
    """BO4: spiral search under contact for the hole."""

    kind: Literal["find_hole"]


class _Wiggle(_Strict):
    amplitude_rad: float = Field(ge=0, description="Tilt amplitude about x and y [rad].")
    frequency_hz: float = Field(gt=0, description="Wiggle frequency [Hz].")


class FindScrew(_BOBase):
    """BO5: align with the screw head by pressing on it."""

    kind: Literal["find_screw"]
    force_n: float = Field(gt=0, description="Pressing force along -z [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pressing force [s].")


class _PushIn(_BOBase):
    force_n: float = Field(gt=0, description="Pushing force along -z [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pushing force [s].")
    depth_m: float = Field(gt=0, description="Nominal depth of the reference below the position [m].")
    wiggle: _Wiggle = Field(description="Orientation wiggle while pushing in.")


class Insert(_PushIn):
    """BO6: peg insertion with wiggling."""

    kind: Literal["insert"]


class Screw(_BOBase):
    """BO7: push-to-trigger screw-driving under constant downward force."""

    kind: Literal["screw"]
    force_n: float = Field(gt=0, description="Pushing force along -z; the driver turns at >= 25 N [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pushing force [s].")


class Plug(_PushIn):
    """BO8: force-driven plugging with wiggling."""

    kind: Literal["plug"]


class Unplug(_BOBase):
    """BO9: intermittent pulling force along +z."""

    kind: Literal["unplug"]
    pull_force_n: float = Field(gt=0, description="Peak pulling force along +z [N].")
    period_s: float = Field(gt=0, description="Period of the intermittent pull [s].")
    duty: float = Field(gt=0, le=1, description="Fraction of each period the pull is on [-].")


BO = Annotated[
    MoveToPose | EstablishContact | FindSocket | FindHole | FindScrew | Insert | Screw | Plug | Unplug,
    Field(discriminator="kind"),
]


class Pose(_Strict):
    """A pose in the robot base frame: position [m] and the vector part of a unit quaternion.

    The paper's x_A, x_B give three position numbers and three quaternion numbers whose
    scalar part is about 0 (|v| ~ 1): the tool pointing down. We store (x, y, z, qx, qy, qz)
    and normalise (qw, qx, qy, qz) with qw = sqrt(max(0, 1 - |v|^2)).
    """

    xyz_m: Vec3 = Field(description="Position of the fixture feature in the base frame [m].")
    quat_xyz: Vec3 = Field(description="Vector part of the tool orientation quaternion [-].")

    @model_validator(mode="before")
    @classmethod
    def _from_six_numbers(cls, data: object) -> object:
        if isinstance(data, (list, tuple)):
            if len(data) != 6:
                raise ValueError(f"a pose is 6 numbers [x, y, z, qx, qy, qz], got {len(data)}")
            return {"xyz_m": tuple(data[:3]), "quat_xyz": tuple(data[3:])}
        return data

    @field_validator("quat_xyz")
    @classmethod
    def _normalisable(cls, v: Vec3) -> Vec3:
        n = math.sqrt(sum(c * c for c in v))
        if not math.isfinite(n) or n < 0.5 or n > 1.05:
            raise ValueError(
                f"quaternion vector part has norm {n:.3f}; expected about 1 (tool pointing down), "
                "between 0.5 and 1.05 so that it can be normalised"
            )
        return v

    def quaternion_wxyz(self) -> tuple[float, float, float, float]:
        """Unit quaternion (w, x, y, z) of the tool orientation."""
        x, y, z = self.quat_xyz
        w = math.sqrt(max(0.0, 1.0 - (x * x + y * y + z * z)))
        n = math.sqrt(w * w + x * x + y * y + z * z)
        return (w / n, x / n, y / n, z / n)


class Blending(_Strict):
    """Sigmoid blending (14)-(19)."""

    duration_s: float = Field(0.5, gt=0, description="T_blend of (14) [s].")
    sharpness: float = Field(10.0, gt=0, description="l of (15) [-].")


class Tank(_Strict):
    """Energy tank (25)-(27)."""

    initial_j: float = Field(1.0, gt=0, description="E_tank(0) [J]; the paper uses 1 J.")
    cap_j: float | None = Field(
        None, gt=0, description="Upper bound on E_tank [J]; None for no cap (the paper states none)."
    )

    @model_validator(mode="after")
    def _cap_above_initial(self) -> Tank:
        if self.cap_j is not None and self.cap_j < self.initial_j:
            raise _field_error(
                "cap_j", f"the cap ({self.cap_j} J) must be at least initial_j ({self.initial_j} J)"
            )
        return self


class Noise(_Strict):
    """Sensor noise, standard deviations of zero-mean Gaussian noise per sample."""

    joint_position_rad: float = Field(0.0, ge=0, description="On each measured joint angle q [rad].")
    joint_velocity_rad_s: float = Field(
        0.0, ge=0, description="On each measured joint velocity q_dot [rad/s]."
    )
    joint_torque_nm: float = Field(0.02, ge=0, description="On each measured joint torque [Nm].")
    wrench_force_n: float = Field(0.1, ge=0, description="On each estimated external force axis [N].")
    wrench_torque_nm: float = Field(0.01, ge=0, description="On each estimated external torque axis [Nm].")


class Randomisation(_Strict):
    """Per-trial uncertainty drawn from the run's seed."""

    fixture_offset_m: float = Field(
        0.0, ge=0, description="Radius of the uniform disc the fixture's true xy offset is drawn from [m]."
    )
    fixture_height_m: float = Field(
        0.0, ge=0, description="Half-width of the uniform range of the fixture's true height offset [m]."
    )
    fixture_yaw_rad: float = Field(
        0.0,
        ge=0,
        le=0.5,
        description="Half-width of the uniform range of the fixture's yaw error about base z [rad].",
    )
    fixture_tilt_rad: float = Field(
        0.0,
        ge=0,
        le=0.1,
        description="Largest tilt of the fixture's axis from vertical [rad]; the angle is uniform in "
        "[0, this], about a horizontal axis of uniform direction.",
    )
    tool_length_m: float = Field(
        0.0,
        ge=0,
        le=0.01,
        description="Half-width of the uniform range of the tool-centre-point length error (true minus "
        "modelled flange-to-tip length) [m].",
    )
    tool_mass_fraction: float = Field(
        0.0,
        ge=0,
        lt=0.5,
        description="Half-width of the uniform range of the relative tool-load mass error (true minus "
        "modelled, over modelled) [-].",
    )
    tool_com_m: float = Field(
        0.0,
        ge=0,
        le=0.05,
        description="Half-width of the uniform range of the tool's centre-of-mass error along each "
        "flange axis [m].",
    )
    retention_scale: tuple[float, float] = Field(
        (1.0, 1.0),
        description="Range of the factor on the fixture's retention springs (the USB socket's tabs); "
        "fixtures without springs ignore it [-].",
    )
    friction: tuple[float, float] = Field(
        (0.8, 1.0), description="Range of the sliding friction coefficient of tool-fixture contact [-]."
    )
    start_joint_spread_rad: float = Field(
        0.02, ge=0, description="Half-width of the uniform spread added to each start joint angle [rad]."
    )

    @field_validator("friction", "retention_scale")
    @classmethod
    def _positive_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        lo, hi = v
        if not 0 < lo <= hi:
            raise ValueError(f"range must satisfy 0 < low <= high, got {list(v)}")
        return v


class Simulation(_Strict):
    """Simulation and detector settings."""

    dt_s: float = Field(0.001, gt=0, le=0.005, description="Control and physics step [s] (1 kHz).")
    noise: Noise = Field(default_factory=Noise, description="Sensor noise.")
    randomisation: Randomisation = Field(default_factory=Randomisation, description="Per-trial uncertainty.")
    detector_every_n_steps: int = Field(
        10, ge=1, description="The learned detector runs every N control steps [-]."
    )
    observer_gain_1_s: float = Field(
        200.0, gt=0, description="Gain of the generalised-momentum observer of f_ext [1/s]."
    )
    tare_window_s: tuple[float, float] = Field(
        (0.05, 0.25),
        description="The f_ext estimate is tared: its mean over this window of the run (the robot "
        "starting the move-to-pose in free space) is subtracted from the end of the window on, as a "
        "cell zeroes its force sensing before a process; it removes the constant bias of the tool-load "
        "model error [s].",
    )
    nullspace_stiffness_nm_rad: float = Field(
        5.0, ge=0, description="Null-space posture stiffness towards the start configuration [Nm/rad]."
    )
    post_roll_s: float = Field(
        0.5,
        ge=0,
        description="After the last BO ends the robot holds the pose it has this long [s] (no force "
        "target, no motion); success is judged from the physical state at the end of this hold.",
    )
    hold_stiffness: Vec6 = Field(
        (700.0, 700.0, 700.0, 50.0, 50.0, 50.0),
        description="K_C of the post-roll hold, critically damped, no force control [N/m, Nm/rad] "
        "(default: Table I's BO1).",
    )
    max_contact_force_n: float = Field(
        150.0, gt=0, description="The run stops as a controller fault above this true contact force [N]."
    )

    @field_validator("tare_window_s")
    @classmethod
    def _tare_window(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 <= v[0] < v[1]:
            raise ValueError(f"tare window must satisfy 0 <= start < end, got {list(v)}")
        return v

    @field_validator("hold_stiffness")
    @classmethod
    def _hold_stiffness_non_negative(cls, v: Vec6) -> Vec6:
        _positive(v, "hold_stiffness")
        return v


class Positions(_Strict):
    """Where the fixture stands: the paper's execution positions and training positions."""

    A: Pose = Field(description="Execution position x_A of the paper.")
    B: Pose = Field(description="Execution position x_B of the paper.")
    training: dict[str, Pose] = Field(
        default_factory=dict, description="Training positions, named; each must differ from A and B."
    )
    min_separation_m: float = Field(
        0.02, gt=0, description="Training positions must be at least this far from A and B [m]."
    )

    @model_validator(mode="after")
    def _training_differs(self) -> Positions:
        # Training positions must differ from A and B (Sec. III.B), else results are not generalisation.
        for name, pose in self.training.items():
            if name in ("A", "B"):
                raise _field_error(
                    f"training.{name}",
                    f"a training position may not be named {name!r} (A and B are the execution positions)",
                )
            for ref_name, ref in (("A", self.A), ("B", self.B)):
                d = math.dist(pose.xyz_m, ref.xyz_m)
                if d < self.min_separation_m:
                    raise _field_error(
                        f"training.{name}",
                        f"training position {name!r} is {d * 1000:.1f} mm from {ref_name}; it must "
                        f"differ by at least {self.min_separation_m * 1000:.0f} mm (min_separation_m)",
                    )
        return self

    def get(self, name: str) -> Pose:
        """The pose called ``name`` (A, B or a training position)."""
        if name == "A":
            return self.A
        if name == "B":
            return self.B
        if name in self.training:
            return self.training[name]
        known = ", ".join(["A", "B", *self.training])
        raise KeyError(f"unknown position {name!r}; this recipe has {known}")


TOOLS_FOR_FIXTURE: dict[str, tuple[str, ...]] = {
    "plate": ("peg_6mm", "peg_3mm", "usb_plug", "screwdriver", "screwdriver_hex6"),
    "usb_socket": ("usb_plug",),
    "peg_hole_6mm": ("peg_6mm",),
    "peg_hole_3mm": ("peg_3mm",),
    "screw_m4": ("screwdriver",),
    "screw_m8": ("screwdriver_hex6",),
}
"""Tools that can serve each fixture (any tool can touch the plate)."""


class Recipe(_Strict):
    """A process: tool, fixture, positions and the BO sequence, with blending, tank and simulation."""

    name: str = Field(description="Process name, e.g. 'usb'.")
    description: str = Field("", description="One line for `blendctl recipes`.")
    tool: Literal["peg_6mm", "peg_3mm", "usb_plug", "screwdriver", "screwdriver_hex6"] = Field(
        description="Tool on the flange."
    )
    fixture: Literal["plate", "usb_socket", "peg_hole_6mm", "peg_hole_3mm", "screw_m4", "screw_m8"] = Field(
        description="Fixture the process works on."
    )
    positions: Positions = Field(description="Execution and training positions.")
    bos: list[BO] = Field(min_length=1, description="The BO sequence, executed in order.")
    blending: Blending = Field(default_factory=Blending, description="Sigmoid blending (14)-(19).")
    tank: Tank = Field(default_factory=Tank, description="Energy tank (25)-(27).")
    simulation: Simulation = Field(default_factory=Simulation, description="Simulation settings.")

    # Whether each BO's termination fits its kind is checked per BO (_BOBase._termination_fits_kind),
    # so that errors name the field: bos.N.termination.learned.model.

    @model_validator(mode="after")
    def _tool_serves_fixture(self) -> Recipe:
        # A plug on a screw or a 6 mm peg in the 3 mm hole loads and then cannot succeed: refuse it here.
        tools = TOOLS_FOR_FIXTURE.get(self.fixture, ())
        if self.tool not in tools:
            raise _field_error(
                "tool",
                f"tool {self.tool!r} cannot serve fixture {self.fixture!r}; "
                f"tools for {self.fixture}: {', '.join(tools) or 'none'}",
            )
        return self


_MAX_BYTES = 1 << 20
"""Largest recipe file read [bytes]; a recipe is a few kB."""

_MAX_VALUES = 100_000
"""Most values a recipe may expand to: YAML aliases can make a small file enormous."""

_MAX_DEPTH = 32
"""Deepest nesting of a recipe's YAML; a real recipe is about 6 deep."""

_MISSING = object()

_SHAPE_ERRORS = (
    "literal_error",
    "model_type",
    "model_attributes_type",
    "dict_type",
    "list_type",
    "tuple_type",
)


def _shape(tp: Any) -> tuple[str, Any]:
    """Classify an annotation: model, tagged (discriminated) or plain union, list, dict, tuple or leaf."""
    origin = get_origin(tp)
    if origin is Annotated:
        inner, *meta = get_args(tp)
        if any(getattr(m, "discriminator", None) for m in meta):
            return "tagged", tuple(a for a in get_args(inner) if a is not type(None))
        return _shape(inner)
    if origin in (Union, types.UnionType):
        members = tuple(a for a in get_args(tp) if a is not type(None))
        return _shape(members[0]) if len(members) == 1 else ("union", members)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "model", tp
    if origin is list:
        return "list", get_args(tp)[0]
    if origin is dict:
        return "dict", get_args(tp)[1]
    if origin is tuple:
        return "tuple", tuple(a for a in get_args(tp) if a is not Ellipsis)
    return "leaf", tp


def _tags_of(tp: Any) -> tuple[str, ...]:
    """Values of a union member's ``kind`` literal (its discriminator tags)."""
    field = getattr(tp, "model_fields", {}).get("kind")
    return tuple(str(a) for a in get_args(field.annotation)) if field is not None else ()


def _describe(tp: Any) -> str:
    """An annotation in words: ``'critical'``, ``a list of 6 numbers``, ``Pose``."""
    origin = get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in get_args(tp))
    if origin is tuple:
        args = [a for a in get_args(tp) if a is not Ellipsis]
        what = "numbers" if all(a is float for a in args) else "values"
        return f"a list of {len(args)} {what}"
    return getattr(tp, "__name__", str(tp))


class _Loc:
    """A pydantic error location translated to the field path the user wrote.

    Pydantic inserts union tags (``bos.1.establish_contact.gains``) and union-member labels
    (``damping.literal['critical']``); this walks the recipe models alongside the location,
    drops both, and remembers what it passed (the model owning the last field, the union).
    """

    def __init__(self, raw: tuple[int | str, ...]) -> None:
        self.path: list[int | str] = []
        self.owner: type[BaseModel] | None = None
        self.union: tuple[Any, ...] = ()
        self.union_at = -1
        tp: Any = Recipe
        for seg in raw:
            shape, arg = _shape(tp)
            if shape == "tagged" and isinstance(seg, str):
                tp = next((m for m in arg if seg in _tags_of(m)), None)
                continue
            if shape == "union" and isinstance(seg, str) and not self.union:
                self.union, self.union_at = arg, len(self.path)
                tp = next((m for m in arg if _is_label_of(seg, m)), None)
                continue
            if shape == "model" and isinstance(seg, str):
                self.owner = arg
                field = arg.model_fields.get(seg)
                tp = field.annotation if field is not None else None
            elif shape in ("list", "dict"):
                tp = arg
            elif shape == "tuple" and isinstance(seg, int) and arg:
                tp = arg[min(seg, len(arg) - 1)]
            else:
                tp = None
            self.path.append(seg)
        self.target: Any = tp

    def dotted(self) -> str:
        """The path as ``bos.1.gains.stiffness``."""
        return ".".join(str(p) for p in self.path) or "<recipe>"


def _is_label_of(label: str, tp: Any) -> bool:
    """Whether pydantic's union-member label (``literal['critical']``, ``tuple[...]``) names ``tp``."""
    origin = get_origin(tp)
    if origin is Literal:
        return label.startswith("literal[")
    if origin is not None:
        return label.startswith(f"{origin.__name__}[")
    return label == getattr(tp, "__name__", None)


def _short(value: object) -> str:
    """A value for an error message, about 60 characters at most."""
    try:
        text = json.dumps(value) if isinstance(value, (list, dict)) else repr(value)
    except ValueError:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _num(value: object) -> str:
    """A bound from pydantic's error context, without a trailing ``.0``."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def _value_at(data: object, path: list[int | str]) -> object:
    """The input value at ``path``, or ``_MISSING``."""
    for seg in path:
        if isinstance(data, dict) and seg in data:
            data = data[seg]
            continue
        if isinstance(data, list) and isinstance(seg, int) and 0 <= seg < len(data):
            data = data[seg]
            continue
        return _MISSING
    return data


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _closest(word: object, choices: list[str]) -> str:
    """`` (did you mean 'x'?)`` when ``word`` looks like a typo of one of ``choices``."""
    close = difflib.get_close_matches(str(word), choices, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _explain(err: Any, loc: _Loc, data: object) -> str:
    """One pydantic error in words a user understands; may shorten ``loc.path`` (tuple items)."""
    kind, ctx = err["type"], err.get("ctx") or {}
    for k, seg in enumerate(loc.path):
        # A pose written the paper's way, [x, y, z, qx, qy, qz]: point at the number, not at xyz_m.
        if seg in ("xyz_m", "quat_xyz") and isinstance(_value_at(data, loc.path[:k]), list):
            rest = loc.path[k + 1 :]
            if rest and isinstance(rest[0], int):
                rest[0] += 3 if seg == "quat_xyz" else 0
            loc.path[k:] = rest
            break
    value = _value_at(data, loc.path)
    got = f", got {_short(value)}" if value is not _MISSING else ""
    last = loc.path[-1] if loc.path else None
    if kind == "recipe_field":
        return str(ctx["reason"])
    if kind == "extra_forbidden":
        allowed = list(loc.owner.model_fields) if loc.owner is not None else []
        hint = _closest(last, allowed) or (f"; allowed here: {', '.join(allowed)}" if allowed else "")
        return f"unknown field {last!r}{hint}"
    if kind == "missing" and isinstance(last, int):
        # A fixed-length vector (Vec3, Vec6) with too few numbers: report it at the vector.
        loc.path.pop()
        value = _value_at(data, loc.path)
        n = len(value) if isinstance(value, list) else "fewer"
        return f"expected {_describe(_Loc(tuple(err['loc'])[:-1]).target)}, got {n}"
    if kind == "too_long" and get_origin(loc.target) is tuple:
        return f"expected {_describe(loc.target)}, got {ctx.get('actual_length')}"
    if kind == "missing":
        field = loc.owner.model_fields.get(str(last)) if loc.owner is not None else None
        desc = f" ({field.description})" if field is not None and field.description else ""
        return f"required field {last!r} is missing{desc}"
    if kind in ("too_short", "too_long"):
        bound = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        word = "at least" if kind == "too_short" else "at most"
        return f"needs {word} {bound} entr{'y' if bound == 1 else 'ies'}, got {ctx.get('actual_length')}"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        shape, members = _shape(loc.target)
        tags = [t for m in (members if shape == "tagged" else ()) for t in _tags_of(m)]
        noun = "BO" if loc.path and loc.path[0] == "bos" and len(loc.path) == 2 else str(loc.path[-1])
        loc.path.append("kind")
        if kind == "union_tag_not_found":
            return f"missing 'kind'; a {noun} needs one of: {', '.join(tags)}"
        tag = ctx.get("tag")
        return f"unknown {noun} kind {tag!r}{_closest(tag, tags)}; known kinds: {', '.join(tags)}"
    if kind == "literal_error":
        choices = [str(a) for a in get_args(loc.target)] if get_origin(loc.target) is Literal else []
        return f"expected {ctx.get('expected')}{got}{_closest(value, choices) if got else ''}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        if ctx.get("class_name") == "Pose" or loc.target is Pose:
            return f"expected a pose: 6 numbers [x, y, z, qx, qy, qz]{got}"
        return f"expected a mapping of fields (key: value){got}"
    words = {
        "float_type": "expected a number",
        "float_parsing": "expected a number",
        "int_type": "expected a whole number",
        "int_parsing": "expected a whole number",
        "int_from_float": "expected a whole number",
        "string_type": "expected text",
        "bool_type": "expected true or false",
        "list_type": "expected a list",
        "tuple_type": "expected a list",
        "finite_number": "must be a finite number",
    }
    if kind in words:
        if kind.startswith(("float", "int")) and isinstance(value, str) and _parses_as_float(value):
            # Quoted numbers, and PyYAML reading 1e3 (YAML 1.1: no dot, no sign) as text.
            return (
                f"{words[kind]}{got}, which YAML reads as text: write a plain number without quotes "
                "(exponents as 1.0e+3)"
            )
        return words[kind] + got
    bounds = {
        "greater_than": ("greater than", "gt"),
        "greater_than_equal": ("at least", "ge"),
        "less_than": ("less than", "lt"),
        "less_than_equal": ("at most", "le"),
    }
    if kind in bounds:
        word, key = bounds[kind]
        return f"must be {word} {_num(ctx.get(key))}{got}"
    if kind in ("value_error", "assertion_error") and "error" in ctx:
        return str(ctx["error"])
    return str(err["msg"]) + got


def _problems(exc: ValidationError, data: object, root: yaml.Node | None) -> list[tuple[str, str]]:
    """``(where, what)`` per problem: dotted field path with its line, and the message in words."""
    found: dict[tuple[int | str, ...], list[str]] = {}
    unions: dict[tuple[int | str, ...], tuple[tuple[Any, ...], list[str]]] = {}
    for err in exc.errors(include_url=False):
        raw = tuple(err["loc"])
        if err["type"] == "recipe_field":
            raw += tuple(str(err["ctx"]["field"]).split("."))
        loc = _Loc(raw)
        text = _explain(err, loc, data)
        if not loc.union:
            found.setdefault(tuple(loc.path), []).append(text)
            continue
        # Members of a plain union (damping: 'critical' | 6 numbers) fail one by one: merge them.
        key = tuple(loc.path[: loc.union_at])
        found.setdefault(key, [])
        details = unions.setdefault(key, (loc.union, []))[1]
        inner = loc.path[loc.union_at :]
        if inner or not (err["type"] in _SHAPE_ERRORS or err["type"].endswith(("_type", "_parsing"))):
            details.append(f"item {'.'.join(map(str, inner))}: {text}" if inner else text)
    problems: list[tuple[str, str]] = []
    for path, texts in found.items():
        if path in unions:
            members, details = unions[path]
            value = _value_at(data, list(path))
            alternatives = " or ".join(_describe(m) for m in members)
            got = f", got {_short(value)}" if value is not _MISSING else ""
            texts = [*texts, f"must be {alternatives}" + (f"; {'; '.join(details)}" if details else got)]
        dotted = ".".join(str(p) for p in path) or "<recipe>"
        line = _line_of(root, path)
        where = f"{dotted} (line {line})" if line is not None else dotted
        for text in dict.fromkeys(texts):
            problems.append((where, text))
    return problems


def _line_of(root: yaml.Node | None, loc: tuple[int | str, ...]) -> int | None:
    """Line (1-based) of the deepest node of the field path ``loc`` found in the composed YAML."""
    node, line = root, None
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            found = next((v for k, v in node.value if k.value == str(key)), None)
            if found is None:
                break
            node = found
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and 0 <= key < len(node.value):
            node = node.value[key]
        else:
            break
        line = node.start_mark.line + 1
    return line


def _duplicate_keys(root: yaml.Node) -> list[tuple[str, str]]:
    """Keys given twice in one mapping: YAML would silently keep only the last."""
    problems: list[tuple[int, str, str]] = []
    stack: list[tuple[yaml.Node, tuple[str | int, ...]]] = [(root, ())]
    seen: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen:  # an alias: the same node again
            continue
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            first: dict[str, yaml.Node] = {}
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    if k.value in first:
                        line = k.start_mark.line + 1
                        where = ".".join(str(p) for p in (*path, k.value))
                        problems.append(
                            (
                                line,
                                f"{where} (line {line})",
                                f"duplicate key {k.value!r} (first given on line "
                                f"{first[k.value].start_mark.line + 1}); give each field once",
                            )
                        )
                    first.setdefault(k.value, k)
                stack.append((v, (*path, k.value if isinstance(k, yaml.ScalarNode) else "?")))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((v, (*path, i)) for i, v in enumerate(node.value))
    return [(where, what) for _, where, what in sorted(problems)]


def _plain(data: object, budget: list[int], depth: int = 0) -> object:
    """YAML data as JSON types (str keys; dates and other scalars as text), counting values."""
    budget[0] -= 1
    if budget[0] < 0:
        raise OverflowError
    if depth > _MAX_DEPTH:
        raise RecursionError
    if isinstance(data, dict):
        return {(k if isinstance(k, str) else str(k)): _plain(v, budget, depth + 1) for k, v in data.items()}
    if isinstance(data, (list, tuple, set)):
        return [_plain(v, budget, depth + 1) for v in data]
    if data is None or isinstance(data, (bool, int, float, str)):
        return data
    if isinstance(data, (datetime.date, datetime.datetime)):
        return data.isoformat()
    return str(data)


def _load_yaml(text: str, source: str) -> tuple[yaml.Node | None, object]:
    """Compose (for line numbers) and construct the YAML document; raise RecipeError if it is not YAML."""
    loader: yaml.SafeLoader | None = None
    try:
        loader = yaml.SafeLoader(text)
        root = loader.get_single_node()
        if root is not None:
            duplicates = _duplicate_keys(root)
            if duplicates:
                raise RecipeError(source, duplicates)
        data = loader.construct_document(root) if root is not None else None
        return root, _plain(data, [_MAX_VALUES])
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<file>"
        what = f"YAML syntax error: {exc.problem or exc.context}"
        if exc.context and exc.problem and not exc.context.startswith("while"):
            what = f"YAML syntax error: {exc.context}, {exc.problem}"
        elif exc.context and exc.problem and exc.context_mark and mark and exc.context_mark.line != mark.line:
            what += f" ({exc.context} that starts on line {exc.context_mark.line + 1})"
        if "'\\t'" in str(exc.problem):
            what += " (YAML indents with spaces, not tabs)"
        raise RecipeError(source, [(where, what)]) from None
    except yaml.reader.ReaderError as exc:  # a control character in the text
        line = text.count("\n", 0, exc.position) + 1
        char = f"#x{exc.character:04x}" if isinstance(exc.character, int) else repr(exc.character)
        what = f"character {char} is not allowed in YAML ({exc.reason})"
        raise RecipeError(source, [(f"line {line}", what)]) from None
    except yaml.YAMLError as exc:
        raise RecipeError(source, [("<file>", f"not valid YAML: {exc}")]) from None
    except RecursionError:
        raise RecipeError(source, [("<file>", "YAML nested too deeply to be a recipe")]) from None
    except OverflowError:
        raise RecipeError(
            source, [("<file>", f"expands to more than {_MAX_VALUES} values (YAML aliases?); not a recipe")]
        ) from None
    finally:
        if loader is not None:
            loader.dispose()


def parse_recipe(text: str, source: str = "<string>") -> Recipe:
    """Parse and validate recipe YAML text.

    Numbers must be YAML numbers (no ``"0.5"`` strings, no booleans), vectors have their exact
    length, and every cross-field rule of the models holds.

    Args:
        text: The YAML document.
        source: File name used in messages.

    Raises:
        RecipeError: One ``(where, what)`` per problem; ``where`` is the dotted field path with
            its line (``bos.1.gains.stiffness (line 31)``), or the line and column of a YAML
            syntax error.
    """
    root, data = _load_yaml(text, source)
    if data is None:
        raise RecipeError(
            source, [("<file>", "the file is empty; a recipe is a YAML mapping (name, tool, ...)")]
        )
    if not isinstance(data, dict):
        what = "a list" if isinstance(data, list) else f"a {type(data).__name__} ({_short(data)})"
        raise RecipeError(
            source,
            [
                (
                    "<file>",
                    f"the top level must be a mapping of recipe fields (name, tool, ...), not {what}",
                )
            ],
        )
    try:
        # Validated as JSON in strict mode: YAML's types are JSON's, and no "1.0" or true becomes a number.
        return Recipe.model_validate_json(json.dumps(data), strict=True)
    except ValidationError as exc:
        try:
            problems = _problems(exc, data, root)
        except Exception:  # never let message formatting hide the real problem behind a traceback
            problems = [(".".join(map(str, e["loc"])) or "<recipe>", e["msg"]) for e in exc.errors()]
        raise RecipeError(source, problems) from None


def parse_override(item: str) -> tuple[list[str | int], object]:
    """Split one ``KEY=VALUE`` override into its key path and its YAML value.

    ``KEY`` is a dotted path into the recipe (``simulation.randomisation.fixture_offset_m``,
    ``bos.2.timeout_s``: a number picks a list item); ``VALUE`` is read as YAML (``0.004``,
    ``[0.7, 1.4]``, ``learned``).

    Raises:
        RecipeError: No ``=``, an empty key part, or a value that is not YAML.
    """
    where = f"--set {item}"
    key, sep, raw = item.partition("=")
    parts = key.strip().split(".")
    if not sep or not all(p.strip() for p in parts):
        raise RecipeError(
            where, [("<override>", "expected KEY=VALUE with a dotted KEY, e.g. bos.2.timeout_s=20")]
        )
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise RecipeError(where, [("<override>", f"the value is not YAML: {exc}")]) from None
    if value is None:
        raise RecipeError(where, [("<override>", "the value is empty")])
    path: list[str | int] = [int(p) if p.strip().lstrip("-").isdigit() else p.strip() for p in parts]
    return path, _plain(value, [_MAX_VALUES])


def apply_overrides(text: str, overrides: list[str], source: str) -> tuple[Recipe, str]:
    """The recipe ``text`` with ``--set KEY=VALUE`` overrides applied, validated, and its new YAML.

    A missing mapping key is created (the models reject unknown fields by name); a list index
    must exist. Without overrides the text is returned unchanged (comments kept).

    Raises:
        RecipeError: A malformed override, a path through a non-container or past a list's end,
            or an overridden recipe that does not validate (named with the overrides).
    """
    if not overrides:
        return parse_recipe(text, source), text
    _root, data = _load_yaml(text, source)
    for item in overrides:
        path, value = parse_override(item)
        node: object = data
        for depth, part in enumerate(path):
            last = depth == len(path) - 1
            here = ".".join(map(str, path[:depth])) or "<recipe>"
            if isinstance(node, dict) and isinstance(part, str):
                if last:
                    node[part] = value
                else:
                    node = node.setdefault(part, {})
            elif isinstance(node, list) and isinstance(part, int):
                if not -len(node) <= part < len(node):
                    raise RecipeError(
                        f"{source} with --set {item}", [(here, f"has {len(node)} items; no item {part}")]
                    )
                if last:
                    node[part] = value
                else:
                    node = node[part]
            else:
                kind = "a list (use an index)" if isinstance(node, list) else f"a {type(node).__name__}"
                raise RecipeError(
                    f"{source} with --set {item}", [(here, f"is {kind}; cannot set {part!r} in it")]
                )
    new_text = f"# {source} with " + " ".join(f"--set {o}" for o in overrides) + "\n"
    new_text += yaml.safe_dump(data, sort_keys=False)
    return parse_recipe(new_text, f"{source} with " + ", ".join(overrides)), new_text


def load_recipe(path: str | Path) -> Recipe:
    """Load and validate the recipe file at ``path`` (UTF-8 YAML); raise :class:`RecipeError`."""
    p = Path(path)
    try:
        if not p.exists():
            raise RecipeError(str(p), [("<file>", "no such file")])
        if p.is_dir():
            raise RecipeError(str(p), [("<file>", "is a directory, not a recipe file")])
        if not p.is_file():
            raise RecipeError(str(p), [("<file>", "not a regular file")])
        size = p.stat().st_size
        if size > _MAX_BYTES:
            raise RecipeError(str(p), [("<file>", f"{size} bytes is too large for a recipe (limit 1 MiB)")])
        raw = p.read_bytes()
    except OSError as exc:
        raise RecipeError(str(p), [("<file>", f"cannot read: {exc.strerror or exc}")]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise RecipeError(
            str(p),
            [
                (
                    f"line {line}",
                    f"not UTF-8 text (byte 0x{raw[exc.start]:02x} cannot be decoded); save it as UTF-8",
                )
            ],
        ) from None
    return parse_recipe(text, str(p))


def _shipped_dir(folder: str) -> Path:
    """A folder shipped with blendctl (``recipes``, ``models``): where the installed package holds it.

    A wheel carries the repository's top-level ``recipes/`` and ``models/`` inside the package
    (``blendctl/recipes``, pyproject's package-dir); a source checkout or an editable install has
    them beside the package. If neither exists, the wheel's place is returned, so that a message
    names where they should have been.
    """
    package = Path(__file__).resolve().parent
    candidates = (package / folder, package.parent / folder)
    return next((c for c in candidates if c.is_dir()), candidates[0])


def recipes_dir() -> Path:
    """Folder of the shipped recipes (the repository's ``recipes/``; inside the package once installed)."""
    return _shipped_dir("recipes")


def models_dir() -> Path:
    """Folder of the shipped detector models (``*.safetensors``, ``*.json`` sidecars), as recipes_dir."""
    return _shipped_dir("models")


def resolve_process(process: str) -> Path:
    """Map a process name (``usb``) or a path to a recipe file (a shipped name wins over a folder)."""
    p = Path(process)
    if p.is_file() or p.suffix in (".yaml", ".yml"):
        return p
    folder = recipes_dir()
    candidate = folder / f"{process}.yaml"
    if candidate.is_file():
        return candidate
    if p.exists():
        return p
    known = ", ".join(sorted(f.stem for f in folder.glob("*.yaml")))
    if not known:
        state = "holds no *.yaml file" if folder.is_dir() else "does not exist"
        what = f"no such process or file, and no recipe is shipped: {folder} {state} (incomplete install?)"
        raise RecipeError(process, [("<process>", what)])
    raise RecipeError(process, [("<process>", f"no such process or file; shipped processes are: {known}")])
