"""The disturbance scenarios of ``docs/results/scenario-*``: their recipe overrides, in one place.

Each scenario is a list of ``--set`` overrides (recovery on, and the ``simulation.disturbances``
it declares) that ``scripts/scenarios.sh`` hands to ``blendctl campaign`` and
``scripts/bench_loop.py --scenario`` to its trials. The timings were chosen at the training
positions only (oracle, T1 and T3, seed 102): the shortest search lasted 0.5 s and the shortest
plug/insert/screw 0.88 s, so a start drawn 0.1-0.4 s after the BO begins falls inside it. The
push magnitudes and lengths (10-30 N for 0.1-0.3 s) were set when the scenarios were specified,
not tuned on any run, in a horizontal direction drawn over the whole circle.

``python -m blendctl.experiments.scenarios NAME`` prints a scenario's overrides, one a line.
"""

from __future__ import annotations

import sys

_SEARCH = "[find_socket, find_hole, find_screw]"
_INSERT = "[plug, insert, screw]"
_RECOVERY_ON = "simulation.recovery=true"


def _shift(during: str, distance_m: float) -> str:
    return (
        f"simulation.disturbances=[{{kind: fixture_shift, during: {during}, after_s: [0.1, 0.4], "
        f"distance_m: [{distance_m}, {distance_m}]}}]"
    )


def _push(during: str) -> str:
    return (
        f"simulation.disturbances=[{{kind: push, during: {during}, after_s: [0.1, 0.4], "
        "force_n: [10, 30], duration_s: [0.1, 0.3]}]"
    )


SCENARIOS: dict[str, tuple[str, ...]] = {
    "recovery-on": (_RECOVERY_ON,),
    "shift-search-1mm": (_RECOVERY_ON, _shift(_SEARCH, 0.001)),
    "shift-search-2mm": (_RECOVERY_ON, _shift(_SEARCH, 0.002)),
    "shift-insert-1mm": (_RECOVERY_ON, _shift(_INSERT, 0.001)),
    "shift-insert-2mm": (_RECOVERY_ON, _shift(_INSERT, 0.002)),
    "push-search": (_RECOVERY_ON, _push(_SEARCH)),
    "push-insert": (_RECOVERY_ON, _push(_INSERT)),
    # push-insert's pushes with the robot's collision reflex on at its defaults, so the two compare
    "reflex-push-insert": (_RECOVERY_ON, "simulation.reflex={}", _push(_INSERT)),
}
"""Scenario name -> its ``--set`` overrides (``docs/results/scenario-NAME``)."""


def overrides(name: str) -> tuple[str, ...]:
    """The ``--set`` overrides of scenario ``name``.

    Raises:
        KeyError: No such scenario (the message names the known ones).
    """
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})") from None


def main(argv: list[str]) -> int:
    """Print the overrides of the one scenario named in ``argv``, one a line; 2 on bad input."""
    if len(argv) != 1:
        known = ", ".join(SCENARIOS)
        print(f"usage: python -m blendctl.experiments.scenarios NAME (one of: {known})", file=sys.stderr)
        return 2
    try:
        print("\n".join(overrides(argv[0])))
    except KeyError as err:
        print(err.args[0], file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
