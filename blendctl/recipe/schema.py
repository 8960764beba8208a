"""The recipe schema: pydantic models that are the one source of truth for a process.

A recipe names a tool and a fixture, where the fixture may stand (execution positions A and
B of the paper, training positions that differ from both), and the ordered basic operations
(BOs) of Table I with their UFIC gains, references and termination. Everything is checked
at validation (``extra="forbid"``, cross-field validators), so a recipe that validates is a
recipe that can run. Reading YAML and explaining its errors is :mod:`blendctl.recipe.loading`.

Imports nothing heavy (pydantic only): ``blendctl validate`` never touches MuJoCo or torch.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    GetJsonSchemaHandler,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema, PydanticCustomError

from blendctl.vocabulary import MODEL_FOR_KIND

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]

# --- Bounds: what a recipe may ask of the simulated cell, each with its reason ------------------

SAFE_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
"""A name that becomes a file or folder name (a recipe's ``name``, a training position's): 1-64
letters, digits, ``_``, ``.`` or ``-``, starting with a letter or digit. So no ``/``, no ``..``, no
absolute path and no control character: a log of ``--log-dir L`` stays under ``L``."""

DT_RANGE_S = (0.0005, 0.002)
"""Allowed control and physics step [s]. The controller (Table I's gains, the 200/s momentum
observer), MuJoCo's soft contacts and the detectors' 500-sample window were built and tuned at
1 kHz (the paper's loop); within a factor of 2 of it they hold. A smaller step only multiplies
the steps and the log (1e-9 s never ends), a larger one leaves the contact model unresolved."""

MAX_BO_TIMEOUT_S = 120.0
"""Longest BO timeout [s]: 3x the longest shipped one (a 40 s spiral search). Also bounds any
other time inside a BO (a move's duration, a settle time, a disturbance's start)."""

MAX_POST_ROLL_S = 5.0
"""Longest post-roll hold [s]: 10x the shipped 0.5 s; success is judged at its end."""
REFLEX_FORCE_N: Vec3 = (20.0, 20.0, 45.0)
"""Default reflex thresholds along base x, y, z of the sensed f_ext [N] (:class:`Reflex`)."""
REFLEX_TORQUE_NM: Vec3 = (25.0, 25.0, 25.0)
"""Default reflex thresholds about base x, y, z of the sensed f_ext [Nm]: libfranka's default."""
REFLEX_FILTER_S = 0.01
"""Default time constant of the reflex's low-pass of f_ext [s]."""
REFLEX_BRAKE_DAMPING_NMS_RAD = 1.0e4
"""Default viscous damping of each arm joint's brake in a reflex stop [Nm s/rad] (:class:`Reflex`)."""
MAX_REFLEX_BRAKE_DAMPING_NMS_RAD = 1.0e6
"""Largest brake damping [Nm s/rad]: beyond it nothing moves that 1e4 lets creep."""
MAX_REFLEX_FORCE_N = 200.0
"""Largest reflex force threshold [N]: above the Panda's payload-and-push envelope, no reflex."""
MAX_REFLEX_TORQUE_NM = 100.0
"""Largest reflex moment threshold [Nm]."""
MAX_REFLEX_FILTER_S = 0.1
"""Longest reflex filter time constant [s]."""

MAX_RUN_S = 600.0
"""Longest run a recipe may ask for, every BO to its timeout and every recovery used, plus the
post-roll [s]: the run's hard wall on simulated time (the executor stops there with
``bo_timeout``) and, with it, on the size of its log."""

MAX_BOS = 32
"""Most BOs in a sequence (the processes of Table I have 2-6)."""

MAX_RECOVERY_TRIES = 10
"""Most recoveries from one BO; each re-runs BOs to their timeouts, so MAX_RUN_S bounds them too."""

PANDA_REACH_M = 0.855
"""The Franka Panda's maximum reach [m] (datasheet), about the shoulder (joint 2)."""

PANDA_SHOULDER_Z_M = 0.333
"""Height of the Panda's shoulder (joint 2) above its base [m] (d_1 of its kinematics)."""

PANDA_MIN_RADIUS_M = 0.15
"""Closest a position may be to the base's vertical axis [m]: nearer, the tool pointing down
would sit over the arm's own base; no shipped position is nearer than 0.37 m."""

MAX_PUSH_N = 60.0
"""Largest push on the tool [N]: twice the scenarios' largest (30 N). The Panda's torque
limits hold the tool against it; far above, the push, not the controller, decides the run (a
1e6 N push empties the tank)."""

MAX_PUSH_S = 2.0
"""Longest push [s]: a push is a pulse (the scenarios' are 0.1-0.3 s), not a new load."""

MAX_SHIFT_M = 0.02
"""Largest fixture shift [m]: 10x the scenarios' largest (2 mm) and 3x the widest spiral search
(7 mm); a bump moves a clamped fixture millimetres, not metres."""

MAX_SHIFT_S = 1.0
"""Longest time a fixture shift may take [s] (a bumped part slides within a fraction of a second)."""

MAX_FIXTURE_ERROR_M = 0.02
"""Largest randomised fixture offset or height error [m] (shipped: at most 3 mm; the
sweeps go to 10 mm)."""

PRINTABLE = r"^[^\x00-\x1f\x7f-\x9f\u2028\u2029\u200e\u200f\u202a-\u202e\u2066-\u2069]*$"
"""Text a recipe may hold where it is shown to a user (descriptions, BO labels): no control
character (ESC, NUL, ...), no line separator and no bidirectional override (U+202E)."""

Label = Annotated[str, Field(min_length=1, max_length=64, pattern=PRINTABLE)]
"""A BO label, as shown in logs and tables: printable, 1-64 characters."""


class _Strict(BaseModel):
    # NaN and inf are never a meaningful gain, threshold or duration.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _field_error(field: str, reason: str) -> PydanticCustomError:
    """A cross-field error that names the sub-field at fault.

    Args:
        field: Dotted path relative to the model that raises it (``termination.learned.model``);
            :func:`~blendctl.recipe.loading.parse_recipe` appends it to the error's location.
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

    kind: Literal["pose_reached"] = Field(description="Condition kind; picks this model.")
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

    kind: Literal["risen_above"] = Field(description="Condition kind; picks this model.")
    height_m: float = Field(gt=0, description="Height above the believed position [m].")


class Settled(_Strict):
    """Recipe condition: the BO has run ``duration_s`` and the tool tip speed is below a bound."""

    kind: Literal["settled"] = Field(description="Condition kind; picks this model.")
    duration_s: float = Field(
        gt=0, le=MAX_BO_TIMEOUT_S, description="Minimum time in the BO [s], at most MAX_BO_TIMEOUT_S."
    )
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


class NoProgress(_Strict):
    """A BO fails when the tool tip, pressed at full force, gains too little depth (robot's own state).

    Measured from proprioception only: the tool-tip height over the last ``window_s`` must fall by
    at least ``min_depth_m``, counted once the force ramp is over. A plug that sits beside the
    socket or a peg on the flat beside the hole stops moving down; one that goes in does not.
    """

    min_depth_m: float = Field(gt=0, description="Depth the tip must gain within window_s [m].")
    window_s: float = Field(
        gt=0,
        le=MAX_BO_TIMEOUT_S,
        description="Time over which the depth is measured [s], at most MAX_BO_TIMEOUT_S.",
    )


class Recovery(_Strict):
    """What to do when the BO fails: go back to an earlier BO and try again, a bounded number of times."""

    back_to: Label = Field(description="Label of an earlier BO of the sequence to return to.")
    # "when", not "on": YAML 1.1 (PyYAML) reads a bare key ``on`` as the boolean true.
    when: tuple[Literal["timeout", "no_progress"], ...] = Field(
        min_length=1, description="Failures that trigger the recovery: timeout, no_progress."
    )
    max_tries: int = Field(
        ge=1,
        le=MAX_RECOVERY_TRIES,
        description="Recoveries from this BO at most; then the run fails [-]. At most 10 "
        "(MAX_RECOVERY_TRIES): each re-runs BOs to their timeouts.",
    )


class _BOBase(_Strict):
    name: Label | None = Field(
        None, description="Label shown in logs; defaults to the kind. Unique in the sequence, printable."
    )
    gains: Gains = Field(description="UFIC gains (Table I).")
    termination: Termination = Field(default_factory=Termination, description="When the BO is done.")
    timeout_s: float = Field(
        gt=0,
        le=MAX_BO_TIMEOUT_S,
        description="The BO fails if it has not ended after this [s] (the run fails, or recovers). At "
        "most 120 s (MAX_BO_TIMEOUT_S, 3x the longest shipped search): a run must end.",
    )
    no_progress: NoProgress | None = Field(
        None,
        description="With recovery on, the BO fails early when the tool stops going down (push-in BOs).",
    )
    recover: Recovery | None = Field(
        None, description="Recovery from this BO's failure (off: a failure ends the run)."
    )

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

    @model_validator(mode="after")
    def _recovery_fits(self) -> _BOBase:
        if self.recover is not None and "no_progress" in self.recover.when and self.no_progress is None:
            raise _field_error(
                "recover.when", "no_progress is listed but the BO declares no no_progress condition"
            )
        return self

    @property
    def label(self) -> str:
        """Name used in logs and tables."""
        return self.name or self.kind  # type: ignore[attr-defined]


class MoveToPose(_BOBase):
    """BO1: smoothly reach a pose above the execution position (minimum-jerk reference)."""

    kind: Literal["move_to_pose"] = Field(description="BO kind of Table I; picks this model.")
    offset_m: Vec3 = Field(description="Target relative to the execution position, base frame [m].")
    duration_s: float = Field(
        gt=0,
        le=MAX_BO_TIMEOUT_S,
        description="Duration of the minimum-jerk trajectory [s], at most MAX_BO_TIMEOUT_S.",
    )


class EstablishContact(_BOBase):
    """BO2: advance along -z until the surface pushes back."""

    kind: Literal["establish_contact"] = Field(description="BO kind of Table I; picks this model.")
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

    kind: Literal["find_socket"] = Field(description="BO kind of Table I; picks this model.")


class FindHole(_SpiralSearch):
    """BO4: spiral search under contact for the hole."""

    kind: Literal["find_hole"] = Field(description="BO kind of Table I; picks this model.")


class _Wiggle(_Strict):
    amplitude_rad: float = Field(ge=0, description="Tilt amplitude about x and y [rad].")
    frequency_hz: float = Field(gt=0, description="Wiggle frequency [Hz].")


class FindScrew(_BOBase):
    """BO5: align with the screw head by pressing on it."""

    kind: Literal["find_screw"] = Field(description="BO kind of Table I; picks this model.")
    force_n: float = Field(gt=0, description="Pressing force along -z [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pressing force [s].")


class _PushIn(_BOBase):
    force_n: float = Field(gt=0, description="Pushing force along -z [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pushing force [s].")
    depth_m: float = Field(gt=0, description="Nominal depth of the reference below the position [m].")
    wiggle: _Wiggle = Field(description="Orientation wiggle while pushing in.")


class Insert(_PushIn):
    """BO6: peg insertion with wiggling."""

    kind: Literal["insert"] = Field(description="BO kind of Table I; picks this model.")


class Screw(_BOBase):
    """BO7: push-to-trigger screw-driving under constant downward force."""

    kind: Literal["screw"] = Field(description="BO kind of Table I; picks this model.")
    force_n: float = Field(gt=0, description="Pushing force along -z; the driver turns at >= 25 N [N].")
    force_ramp_s: float = Field(0.2, gt=0, description="Ramp of the pushing force [s].")


class Plug(_PushIn):
    """BO8: force-driven plugging with wiggling."""

    kind: Literal["plug"] = Field(description="BO kind of Table I; picks this model.")


class Unplug(_BOBase):
    """BO9: intermittent pulling force along +z."""

    kind: Literal["unplug"] = Field(description="BO kind of Table I; picks this model.")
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

    @classmethod
    def __get_pydantic_json_schema__(
        cls, core_schema: CoreSchema, handler: GetJsonSchemaHandler, /
    ) -> JsonSchemaValue:
        # A recipe writes a pose as the paper does, six numbers (_from_six_numbers); the loader's
        # strict mode takes no mapping of the two fields, so neither does the schema.
        ref = handler(core_schema)
        target = handler.resolve_ref_schema(ref)
        fields = target.pop("properties")
        for key in ("type", "required", "additionalProperties"):
            target.pop(key)
        items = [*fields["xyz_m"]["prefixItems"], *fields["quat_xyz"]["prefixItems"]]
        words = ("x [m]", "y [m]", "z [m]", "qx [-]", "qy [-]", "qz [-]")
        six = [dict(item, description=word) for item, word in zip(items, words, strict=True)]
        target.update(type="array", prefixItems=six, minItems=len(six), maxItems=len(six))
        return ref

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
        0.0,
        ge=0,
        le=MAX_FIXTURE_ERROR_M,
        description="Radius of the uniform disc the fixture's true xy offset is drawn from [m]; at most "
        "20 mm (MAX_FIXTURE_ERROR_M).",
    )
    fixture_height_m: float = Field(
        0.0,
        ge=0,
        le=MAX_FIXTURE_ERROR_M,
        description="Half-width of the uniform range of the fixture's true height offset [m]; at most "
        "20 mm (MAX_FIXTURE_ERROR_M).",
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


Range = tuple[float, float]

Labels = Annotated[tuple[Label, ...], Field(min_length=1, max_length=MAX_BOS)]
"""BO labels or kinds, at least one; a recipe may write one label without the list (``during: plug``)."""


def _check_range(
    v: Range,
    what: str,
    allow_negative: bool = False,
    within: tuple[float, float] | None = None,
    why: str = "",
) -> Range:
    """``v`` if it is a range ``low <= high`` (non-negative unless allowed) inside ``within``."""
    lo, hi = v
    if lo > hi:
        raise ValueError(f"{what}: the range [{lo}, {hi}] must have low <= high")
    if not allow_negative and lo < 0:
        raise ValueError(f"{what} must be non-negative, got {lo}")
    if within is not None and not within[0] <= lo <= hi <= within[1]:
        raise ValueError(
            f"{what}: the range [{lo:g}, {hi:g}] must lie within [{within[0]:g}, {within[1]:g}]"
            + (f" ({why})" if why else "")
        )
    return v


_TIMES = (0.0, MAX_BO_TIMEOUT_S)
_TURN = (-2 * math.pi, 2 * math.pi)
_WHY_TIME = "a BO lasts at most MAX_BO_TIMEOUT_S"
_WHY_TURN = "an angle about base z; one turn either way covers every direction"


class FixtureShift(_Strict):
    """The fixture is bumped: it moves horizontally by a drawn distance during a BO, and stays there.

    The fixture is then clamped on a sprung planar mount (``blendctl/sim/fixtures/mount.py``), and
    the bump moves the clamp's set-point over ``duration_s``: the part follows on the spring with
    its mass, and lags where the tool holds it back. The believed pose does not change, so the
    controller learns of it only through what the robot senses.
    """

    kind: Literal["fixture_shift"] = Field(description="Disturbance kind; picks this model.")
    during: Labels = Field(
        description="The BO during which the fixture moves: the first BO whose label or kind is listed "
        "(a list serves several recipes, e.g. [find_socket, find_hole, find_screw]).",
    )
    after_s: Range = Field(
        description="When it starts, after the BO first becomes active, drawn [s]; within "
        "[0, MAX_BO_TIMEOUT_S]."
    )
    distance_m: Range = Field(
        description="Horizontal distance moved, drawn [m]; within [0, 0.02] (MAX_SHIFT_M: a bump moves "
        "a clamped fixture millimetres)."
    )
    direction_rad: Range = Field(
        (-math.pi, math.pi),
        description="Direction of the move about base z (0: base x), drawn [rad]; within [-2 pi, 2 pi].",
    )
    duration_s: float = Field(
        0.05,
        gt=0,
        le=MAX_SHIFT_S,
        description="Time the clamp's set-point takes to move [s], at most 1 s (MAX_SHIFT_S).",
    )

    @field_validator("during", mode="before", json_schema_input_type=str | Labels)
    @classmethod
    def _one_or_many(cls, v: object) -> object:
        # one label, or several; a tuple either way (strict mode takes no list for a tuple)
        return (v,) if isinstance(v, str) else tuple(v) if isinstance(v, list) else v

    @field_validator("after_s")
    @classmethod
    def _after(cls, v: Range) -> Range:
        return _check_range(v, "after_s", within=_TIMES, why=_WHY_TIME)

    @field_validator("distance_m")
    @classmethod
    def _distance(cls, v: Range) -> Range:
        return _check_range(v, "distance_m", within=(0.0, MAX_SHIFT_M), why="MAX_SHIFT_M")

    @field_validator("direction_rad")
    @classmethod
    def _direction(cls, v: Range) -> Range:
        return _check_range(v, "direction_rad", allow_negative=True, within=_TURN, why=_WHY_TURN)


class Push(_Strict):
    """An external force pulse on the tool during a BO: a real applied force in the simulation."""

    kind: Literal["push"] = Field(description="Disturbance kind; picks this model.")
    during: Labels = Field(
        description="The BO during which the tool is pushed: the first BO whose label or kind is listed.",
    )
    after_s: Range = Field(
        description="When the pulse starts, after the BO first becomes active, drawn [s]; within "
        "[0, MAX_BO_TIMEOUT_S]."
    )
    force_n: Range = Field(
        description="Magnitude of the force, drawn [N]; within [0, 60] (MAX_PUSH_N, twice the scenarios' "
        "largest: the Panda's torques hold the tool against it)."
    )
    duration_s: Range = Field(
        description="Length of the pulse, drawn [s]; within [0, 2] (MAX_PUSH_S: a pulse, not a new load)."
    )
    direction_rad: Range = Field(
        (-math.pi, math.pi),
        description="Horizontal direction of the force about base z, drawn [rad]; within [-2 pi, 2 pi].",
    )
    elevation_rad: Range = Field(
        (0.0, 0.0),
        description="Angle of the force above the horizontal plane, drawn [rad]; within [-pi/2, pi/2] "
        "(straight down to straight up).",
    )

    @field_validator("during", mode="before", json_schema_input_type=str | Labels)
    @classmethod
    def _one_or_many(cls, v: object) -> object:
        # one label, or several; a tuple either way (strict mode takes no list for a tuple)
        return (v,) if isinstance(v, str) else tuple(v) if isinstance(v, list) else v

    @field_validator("after_s", "force_n", "duration_s")
    @classmethod
    def _ranges(cls, v: Range, info: ValidationInfo) -> Range:
        within, why = {
            "after_s": (_TIMES, _WHY_TIME),
            "force_n": ((0.0, MAX_PUSH_N), "MAX_PUSH_N"),
            "duration_s": ((0.0, MAX_PUSH_S), "MAX_PUSH_S: a push is a pulse"),
        }[str(info.field_name)]
        return _check_range(v, str(info.field_name), within=within, why=why)

    @field_validator("direction_rad")
    @classmethod
    def _direction(cls, v: Range) -> Range:
        return _check_range(v, "direction_rad", allow_negative=True, within=_TURN, why=_WHY_TURN)

    @field_validator("elevation_rad")
    @classmethod
    def _elevation(cls, v: Range) -> Range:
        up = (-math.pi / 2, math.pi / 2)
        return _check_range(v, "elevation_rad", allow_negative=True, within=up, why="down to up")


Disturbance = Annotated[FixtureShift | Push, Field(discriminator="kind")]


def disturbance_bo(during: tuple[str, ...], bos: list[BO]) -> int | None:
    """Index of the first BO whose label or kind is in ``during`` (None: the recipe has none)."""
    return next((i for i, bo in enumerate(bos) if bo.label in during or bo.kind in during), None)


class Reflex(_Strict):
    """The robot's collision reflex, as libfranka's ``setCollisionBehavior`` sets it: per-axis
    thresholds on the *estimated* external wrench (the momentum observer's f_ext the controller
    sees, never the simulator's truth), low-pass filtered. Passed, the robot stops on its joint
    brakes, holds there for ``hold_s`` and runs its error recovery: the current BO's ``recover``
    (with recovery on), else the run ends as ``reflex``. Every default was chosen at the training
    positions only (docs/disturbances.md, "The reflex")."""

    force_n: Vec3 = Field(
        REFLEX_FORCE_N,
        description="Thresholds on |f_ext| along base x, y, z [N], each in (0, 200] (MAX_REFLEX_FORCE_N). "
        "Default 20, 20, 45 N. Along x and y libfranka's 20 N (its examples' setDefaultBehavior): the six "
        "shipped processes' peaks of the filtered f_ext there stay below 4 N at the training positions "
        "T1 and T3. Along z the processes press: the peaks reach 35.3 N (the screws' 34 N press) and "
        "27.7 N (the usb plug), so z takes 45 N, 1.25x the largest, where 20 N would stop every screw "
        "and plug.",
    )
    torque_nm: Vec3 = Field(
        REFLEX_TORQUE_NM,
        description="Thresholds on |moment of f_ext| about base x, y, z at the tool tip [Nm], each in "
        "(0, 100] (MAX_REFLEX_TORQUE_NM). Default 25 Nm: libfranka's setDefaultBehavior; the processes' "
        "peaks at the training positions stay below 0.6 Nm (a push at the tip has no moment there).",
    )
    filter_s: float = Field(
        REFLEX_FILTER_S,
        ge=0,
        le=MAX_REFLEX_FILTER_S,
        description="Time constant T_f of the first-order low-pass of f_ext [s]; 0: unfiltered; at most "
        "0.1 s (MAX_REFLEX_FILTER_S): a reflex slower than that is no reflex. Default 10 ms (a 16 Hz "
        "cut-off): at the training positions it halves the impact spikes of touch-down and plug-in "
        "(along x up to 8.9 N raw, at most 3.9 N filtered; the plate's touch-down along z 25.6 N raw, "
        "11.8 N filtered) and leaves the sustained presses along z as they are (35.3 of 36.5 N), while "
        "a 50 N push still trips 20 N 10 ms after it starts (the observer's own 5 ms included).",
    )
    hold_s: float = Field(
        0.5,
        gt=0,
        le=MAX_POST_ROLL_S,
        description="How long the stopped robot stays on its brakes after the reflex tripped [s], "
        "before its error recovery runs; at most 5 s (MAX_POST_ROLL_S). Default 0.5 s: longer than the "
        "scenarios' pushes (at most 0.3 s), so the tool is at rest again when the recovery starts.",
    )
    brake_damping_nms_rad: float = Field(
        REFLEX_BRAKE_DAMPING_NMS_RAD,
        gt=0,
        le=MAX_REFLEX_BRAKE_DAMPING_NMS_RAD,
        description="The stop's joint brakes, each a viscous damping on its arm joint [Nm s/rad] "
        "(MuJoCo's implicit joint damping, stable at any value) while the controller commands gravity "
        "compensation alone; at most 1e6. Default 1e4: a 50 N push 0.5 m from a joint (25 Nm) creeps "
        "2.5 mrad/s, about 0.4 mm at the tool over a 0.3 s push. A Cartesian hold at libfranka's "
        "3000 N/m and 300 Nm/rad, switched in against a pushed tool, asked more than the joints' "
        "87 Nm, and the clipped torques let the tool run away (peg-lt at T2, seed 1001).",
    )

    @field_validator("force_n", "torque_nm")
    @classmethod
    def _thresholds(cls, v: Vec3, info: ValidationInfo) -> Vec3:
        top, name = (
            (MAX_REFLEX_FORCE_N, "MAX_REFLEX_FORCE_N")
            if info.field_name == "force_n"
            else (MAX_REFLEX_TORQUE_NM, "MAX_REFLEX_TORQUE_NM")
        )
        if not all(0 < x <= top for x in v):
            raise ValueError(f"each threshold must be in (0, {top:g}] ({name}), got {list(v)}")
        return v


class Simulation(_Strict):
    """Simulation and detector settings."""

    dt_s: float = Field(
        0.001,
        ge=DT_RANGE_S[0],
        le=DT_RANGE_S[1],
        description="Control and physics step [s] (1 kHz), within 0.5-2 ms (DT_RANGE_S): the controller, "
        "the momentum observer, the contact model and the detectors' window were built for 1 kHz.",
    )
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
        le=MAX_POST_ROLL_S,
        description="After the last BO ends the robot holds the pose it has this long [s] (no force "
        "target, no motion); success is judged from the physical state at the end of this hold. At "
        "most 5 s (MAX_POST_ROLL_S).",
    )
    hold_stiffness: Vec6 = Field(
        (700.0, 700.0, 700.0, 50.0, 50.0, 50.0),
        description="K_C of the post-roll hold, critically damped, no force control [N/m, Nm/rad] "
        "(default: Table I's BO1).",
    )
    max_contact_force_n: float = Field(
        150.0,
        gt=0,
        description="The part's damage limit [N]: the true net force the tool exerts on the fixture "
        "(its contacts' forces summed as vectors), held above it for 20 ms, ends the run as `damage` "
        "(strict; no recovery undoes it). The default 150 N is the recipes' force limit from before the "
        "damage verdict, kept unchanged (chosen before any run, never tuned); it stands for a part whose "
        "datasheet gives no rated load, and a real part's rated load belongs here.",
    )
    disturbances: list[Disturbance] = Field(
        default_factory=list,
        description="Position disturbances of each trial (fixture shift, push), drawn from the seed.",
    )
    reflex: Reflex | None = Field(
        None,
        description="The robot's collision reflex on the sensed f_ext (libfranka's collision "
        "thresholds): tripped, the robot stops, holds, logs a `reflex` event and runs the current BO's "
        "`recover`, or the run ends as `reflex`. Off (null), as in the paper; `reflex: {}` takes the "
        "defaults.",
    )
    recovery: bool = Field(
        False,
        description="Whether the BOs' declared recoveries are used, and the run goes on after a premature "
        "transition (judged strictly, and also as completed or not). Off, as in the paper: a failure ends "
        "the run.",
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


def _out_of_reach(xyz_m: Vec3) -> str | None:
    """Why the Panda cannot work at ``xyz_m`` (base frame [m]) whatever its tool, or None.

    A cheap geometric bound, no kinematics (this module stays light): above the table, within
    the arm's reach of its shoulder, not over its base. The reach with the recipe's own tool is
    checked with the kinematics before the first step (:func:`blendctl.sim.reach.check_reach`).
    """
    x, y, z = xyz_m
    if z < 0:
        return f"z = {z:g} m is below the table (its top is z = 0 of the base frame): a fixture stands on it"
    reach = math.dist((0.0, 0.0, PANDA_SHOULDER_Z_M), xyz_m)
    if reach > PANDA_REACH_M:
        return (
            f"{reach:.3f} m from the Panda's shoulder (0, 0, {PANDA_SHOULDER_Z_M} m), beyond its "
            f"{PANDA_REACH_M} m reach (PANDA_REACH_M)"
        )
    if math.hypot(x, y) < PANDA_MIN_RADIUS_M:
        return (
            f"{math.hypot(x, y):.3f} m from the base's axis, nearer than {PANDA_MIN_RADIUS_M} m "
            "(PANDA_MIN_RADIUS_M): the tool would stand over the arm's own base"
        )
    return None


class Positions(_Strict):
    """Where the fixture stands: the paper's execution positions and training positions.

    Each must lie in the Panda's workspace: above the table (z >= 0), within its 0.855 m reach
    of the shoulder and at least 0.15 m from the base's axis (PANDA_REACH_M, PANDA_MIN_RADIUS_M).
    """

    A: Pose = Field(description="Execution position x_A of the paper; in the Panda's workspace.")
    B: Pose = Field(description="Execution position x_B of the paper; in the Panda's workspace.")
    training: dict[Annotated[str, Field(pattern=SAFE_NAME)], Pose] = Field(
        default_factory=dict,
        description="Training positions, named (a name becomes part of a log's file name: SAFE_NAME); "
        "each must differ from A and B.",
    )
    min_separation_m: float = Field(
        0.02, gt=0, description="Training positions must be at least this far from A and B [m]."
    )

    @model_validator(mode="after")
    def _in_workspace(self) -> Positions:
        for name, pose in (("A", self.A), ("B", self.B), *self.training.items()):
            why = _out_of_reach(pose.xyz_m)
            if why is not None:
                field = name if name in ("A", "B") else f"training.{name}"
                raise _field_error(field, f"position {name} {list(pose.xyz_m)}: {why}")
        return self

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

    name: str = Field(
        pattern=SAFE_NAME,
        description="Process name, e.g. 'usb'; it names the log folder, so a safe file name (SAFE_NAME: "
        "1-64 letters, digits, '_', '.', '-', starting with a letter or digit).",
    )
    description: str = Field(
        "", max_length=1000, pattern=PRINTABLE, description="One line for `blendctl recipes` (printable)."
    )
    tool: Literal["peg_6mm", "peg_3mm", "usb_plug", "screwdriver", "screwdriver_hex6"] = Field(
        description="Tool on the flange."
    )
    fixture: Literal["plate", "usb_socket", "peg_hole_6mm", "peg_hole_3mm", "screw_m4", "screw_m8"] = Field(
        description="Fixture the process works on."
    )
    positions: Positions = Field(description="Execution and training positions.")
    bos: list[BO] = Field(
        min_length=1, max_length=MAX_BOS, description="The BO sequence, executed in order (1-32 BOs)."
    )
    blending: Blending = Field(default_factory=Blending, description="Sigmoid blending (14)-(19).")
    tank: Tank = Field(default_factory=Tank, description="Energy tank (25)-(27).")
    simulation: Simulation = Field(default_factory=Simulation, description="Simulation settings.")

    # Whether each BO's termination fits its kind is checked per BO (_BOBase._termination_fits_kind),
    # so that errors name the field: bos.N.termination.learned.model.

    def longest_run_s(self) -> float:
        """The longest a run can take before its post-roll: every BO to its timeout, each blended in,
        and with recovery on, every declared recovery used up (each retry re-running its BOs) [s]."""
        bos, blend_s = self.bos, self.blending.duration_s
        longest_s = sum(bo.timeout_s for bo in bos) + blend_s * len(bos)
        if self.simulation.recovery:
            labels = [bo.label for bo in bos]
            for i, bo in enumerate(bos):
                if bo.recover is not None and bo.recover.back_to in labels[:i]:
                    again = bos[labels.index(bo.recover.back_to) : i + 1]
                    longest_s += bo.recover.max_tries * (
                        sum(b.timeout_s for b in again) + blend_s * len(again)
                    )
        return longest_s

    @model_validator(mode="after")
    def _labels_unique(self) -> Recipe:
        # A label names one BO: recoveries, disturbances and the logs' BO columns find it by label.
        seen: dict[str, int] = {}
        for i, bo in enumerate(self.bos):
            if bo.label in seen:
                raise _field_error(
                    f"bos.{i}.{bo.kind}.name",
                    f"label {bo.label!r} is also BO {seen[bo.label]}'s; give each BO its own name",
                )
            seen[bo.label] = i
        return self

    @model_validator(mode="after")
    def _run_ends(self) -> Recipe:
        # The run's hard wall on simulated time (and so on its log): stated, and checked here.
        total_s = self.longest_run_s() + self.simulation.post_roll_s
        if total_s > MAX_RUN_S:
            raise _field_error(
                "bos",
                f"a run may last {total_s:.0f} s (every BO to its timeout_s, every recovery used, the "
                f"post-roll), more than the {MAX_RUN_S:.0f} s (MAX_RUN_S) a run may take; shorten the "
                "timeouts",
            )
        return self

    @model_validator(mode="after")
    def _names_known_bos(self) -> Recipe:
        # A recovery returns to an earlier BO; a disturbance happens during a BO of this recipe.
        labels = [bo.label for bo in self.bos]
        for i, bo in enumerate(self.bos):
            if bo.recover is not None and bo.recover.back_to not in labels[:i]:
                later = bo.recover.back_to in labels
                raise _field_error(
                    f"bos.{i}.{bo.kind}.recover.back_to",  # the union tag, as pydantic's own paths carry it
                    f"{bo.recover.back_to!r} is {'not before' if later else 'not a BO of'} {bo.label!r}; "
                    f"a recovery returns to an earlier BO: {', '.join(labels[:i]) or 'none'}",
                )
        for j, dist in enumerate(self.simulation.disturbances):
            if disturbance_bo(dist.during, self.bos) is None:
                raise _field_error(
                    f"simulation.disturbances.{j}.{dist.kind}.during",
                    f"the recipe has no BO {' or '.join(dist.during)}; its BOs: {', '.join(labels)}",
                )
        return self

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


SCHEMA_FILE = "recipe.schema.json"
"""The committed copy of :func:`json_schema` beside the shipped recipes; each names it on its first line."""


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a recipe as YAML writes it, for editors and ``blendctl schema``.

    Derived from the models, so it cannot disagree with them on fields, types, bounds, units (in
    the descriptions) or unknown keys; a pose is six numbers, each BO union a ``oneOf`` tagged by
    ``kind``. The cross-field rules (a kind's termination, the quaternion's norm, low <= high, the
    tool for the fixture) are :func:`~blendctl.recipe.loading.parse_recipe`'s alone: a recipe
    the schema accepts may still fail ``blendctl validate``.
    """
    schema = Recipe.model_json_schema(mode="validation")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$comment": f"Written by `blendctl schema` from blendctl's recipe models; do not edit. "
        f"Regenerate: blendctl schema --out recipes/{SCHEMA_FILE}",
        **schema,
        "title": "blendctl recipe",
    }
