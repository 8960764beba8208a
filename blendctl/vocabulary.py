"""The words many rooms share, said once: methods, events, PQMs, models, seeds and positions.

Pure Python (no numpy, torch, numba or mujoco), so that a config module, the report or the
dataset reader can name a method or a PQM without loading a heavy library. Every other module
imports these names from here; ``tests/test_architecture.py`` greps for copies.
"""

from __future__ import annotations

from enum import StrEnum


class Method(StrEnum):
    """Switching methods: who decides that the current BO is done."""

    LEARNED = "learned"
    """BiLSTM detectors with the moving average and threshold of Table II (Sec. III.A)."""
    ORACLE = "oracle"
    """The simulator's ground truth: the upper bound no real robot has."""
    BASELINE = "baseline"
    """The paper's position thresholds with a hard switch (Sec. III.B.4)."""
    DELAYED_ORACLE = "delayed_oracle"
    """The ground truth plus a random hold after each true end (recording training data)."""


CAMPAIGN_METHODS: tuple[Method, ...] = (Method.LEARNED, Method.BASELINE, Method.ORACLE)
"""Methods a campaign may compare, in the report's order."""

DEFAULT_CAMPAIGN_METHODS: tuple[Method, ...] = (Method.LEARNED, Method.BASELINE)
"""The paper's comparison (Sec. III): learned blending against the baseline."""

RECORD_METHOD = Method.DELAYED_ORACLE
"""The method a recording runs with: windows after each true end are kept for training."""


class EventKind(StrEnum):
    """Kinds of the run log's ``/events`` messages that the loop writes."""

    BO_START = "bo_start"
    """A BO becomes current (``index``, ``bo``, ``tank_j``)."""
    BO_END = "bo_end"
    """The switching policy ends the current BO (``index``, ``bo``, ``tank_j``, ``cause``: an
    :class:`EndCause`). A BO that fails (timeout, no progress) has none: a ``recovery`` or the
    run's ``failure`` event says why it stopped."""
    BLEND_START = "blend_start"
    """The sigmoid blend from ``src`` to ``dst`` begins, (14)-(19)."""
    BLEND_END = "blend_end"
    """The blend's weight reached 1: ``bo`` is current alone."""
    TRUE_END = "true_end"
    """The simulator's ground truth marks BO ``index`` done (the referee's view, not the robot's)."""
    PROCESS_END = "process_end"
    """The last BO ended; the post-roll hold of ``post_roll_s`` follows."""
    RECOVERY = "recovery"
    """BO ``src`` failed (``reason``: bo_timeout, no_progress, reflex): back to BO ``dst``, try ``try``."""
    REFLEX = "reflex"
    """The robot's collision reflex tripped (``axis``, filtered ``value`` and ``threshold`` of the
    sensed f_ext [N or Nm], BO ``index``/``bo``, ``hold_s``): it stops and holds, then its error
    recovery runs (a ``recovery`` with reason ``reflex``, or the run ends as ``reflex``)."""
    DISTURBANCE = "disturbance"
    """A declared disturbance begins (``what``: fixture_shift or push, and what was drawn)."""
    DISTURBANCE_END = "disturbance_end"
    """A disturbance is over (for a fixture shift: the fixture's true pose after it)."""


class EndCause(StrEnum):
    """What ended a BO: the ``cause`` of its ``bo_end`` event, decided by the switching policy."""

    DETECTOR = "detector"
    """Learned switching: the moving average of the BO's detector exceeded delta, (13)."""
    THRESHOLD = "threshold"
    """The baseline: the tool tip crossed the BO's position threshold (Sec. III.B.4)."""
    TRUE_END = "true_end"
    """The oracle: the simulator's ground truth marked the BO done (the delayed oracle: after its hold)."""
    POSE_REACHED = "pose_reached"
    """The recipe condition ``pose_reached``: the tool tip arrived at the BO's target."""
    RISEN_ABOVE = "risen_above"
    """The recipe condition ``risen_above``: the tool tip rose above a height."""
    SETTLED = "settled"
    """The recipe condition ``settled``: the BO ran its time and the tool tip came to rest."""


END_CAUSE_WORDS: dict[EndCause, str] = {
    EndCause.DETECTOR: "detector fire",
    EndCause.THRESHOLD: "position threshold",
    EndCause.TRUE_END: "true end (oracle)",
    EndCause.POSE_REACHED: "pose reached",
    EndCause.RISEN_ABOVE: "risen above",
    EndCause.SETTLED: "settled",
}
"""What ``inspect`` and ``plot`` call each :class:`EndCause`."""


class Outcome(StrEnum):
    """How a run ended: the kind of a log's last event."""

    SUCCESS = "success"
    FAILURE = "failure"
    INTERRUPTED = "interrupted"
    ERROR = "error"


OUTCOMES: tuple[Outcome, ...] = tuple(Outcome)
"""Every outcome, in order of declaration."""

PQM_NAMES: tuple[str, ...] = (
    *(f"x_{a}" for a in ("px", "py", "pz", "rx", "ry", "rz")),
    *(f"xd_{a}" for a in ("vx", "vy", "vz", "wx", "wy", "wz")),
    *(f"fext_{a}" for a in ("fx", "fy", "fz", "mx", "my", "mz")),
    *(f"tau_j{i}" for i in range(1, 8)),
    "dist_x",
    "dist_y",
    "dist_z",
    "dist_norm",
    "e_ke",
    "e_pe",
    "e_pe_dot",
)
"""The 32 process-quality metrics s_t of (7), in the paper's order (:mod:`blendctl.control.pqm`)."""

N_PQM = len(PQM_NAMES)
"""PQMs per step, (7) [-]."""

INPUT_SIZE = N_PQM
"""Detector inputs per step: one per PQM [-]."""

WINDOW = 500
"""Samples per detector window: 0.5 s at 1 kHz (Sec. III.A) [-]."""

BO_KINDS: tuple[str, ...] = (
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

MODEL_NAMES: tuple[str, ...] = tuple(dict.fromkeys(m for m in MODEL_FOR_KIND.values() if m is not None))
"""Table II model names, in recipe order."""


def kinds_for_model(name: str) -> list[str]:
    """BO kinds whose end the Table II model ``name`` decides (``screw_driving`` -> ``[screw]``)."""
    return [kind for kind, model in MODEL_FOR_KIND.items() if model == name]


TRUE_END_FLAG: dict[str, str] = {
    "establish_contact": "contact",
    "find_socket": "socket_found",
    "find_hole": "hole_found",
    "find_screw": "screw_engaged",
    "insert": "inserted",
    "plug": "plugged",
    "unplug": "unplugged",
    "screw": "seated",
}
"""Ground-truth flag that marks the true end of each BO kind (move-to-pose: its condition)."""

PAPER_VARIANTS: tuple[str, ...] = ("usb", "peg-ht", "peg-lt", "screw-big", "screw-small")
"""The paper's five process variants (Sec. III), in the report's order."""

EVALUATION_POSITIONS: tuple[str, ...] = ("A", "B")
"""Execution positions of the experiments (Sec. III): never used for training or tuning."""

EVALUATION_SEEDS = range(1, 11)
"""Seeds of the experiments (Sec. III; docs/design.md): never used for training or tuning."""

TUNING_SEEDS = range(101, 106)
"""Seeds the baseline's thresholds were tuned on (at training positions only)."""

SEED_BLOCK_SIZE = 1000
"""Seeds per variant's recording block."""

RECORD_SEED_BLOCKS: dict[str, int] = {
    "usb": 1000,
    "peg-lt": 2000,
    "peg-ht": 3000,
    "screw-small": 4000,
    "screw-big": 5000,
    "touch": 6000,
}
"""First recording seed of each shipped process: one block of ``SEED_BLOCK_SIZE`` seeds each."""

RECORD_DERIVED_BLOCKS_START = 10_000
"""First recording seed of the blocks of other recipes, above every shipped block."""
