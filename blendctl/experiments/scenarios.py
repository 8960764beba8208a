"""The disturbance scenarios of ``docs/results/scenario-*``: their recipe overrides, in one place.

Each scenario is a list of ``--set`` overrides (recovery on, and the ``simulation.disturbances``
it declares) that ``scripts/scenarios.sh`` hands to ``blendctl campaign`` and
``scripts/bench_loop.py --scenario`` to its trials. The timings were chosen at the training
positions only (oracle, T1 and T3, seed 102): the shortest search lasted 0.5 s and the shortest
plug/insert/screw 0.88 s, so a start drawn 0.1-0.4 s after the BO begins falls inside it. The
push magnitudes and lengths (10-30 N for 0.1-0.3 s) were set when the scenarios were specified,
not tuned on any run, in a horizontal direction drawn over the whole circle.

Every disturbance must name a BO of every process the campaign runs (the recipe refuses one that
does not), and ``during`` picks the first BO *in the recipe's order* whose label or kind it lists;
so a disturbance meant for the screws' ``find_screw`` or ``screw`` names the search or the
insertion of the other processes too.

The two later scenarios, with their numbers measured the same way (oracle at T1 and T3 only;
never a run at A or B, never a seed 1-10):

* BO windows, from the BO first active (its blend in) to its end, of clean oracle runs at T1 and
  T3, seed 102, all six processes: establish contact 1.54-2.12 s (shortest peg-lt and peg-ht at
  T3, 1.537 s; screw-small 1.63, screw-big 1.79, touch 1.57, usb 2.07), the searches 0.50-5.11 s,
  plug/insert/screw 0.88-1.82 s. A start 0.1-0.4 s in falls inside every one of them, and a pulse
  of at most 0.3 s is over by 0.7 s, inside every establish contact (an oracle search can be its
  0.5 s blend alone, as in the scenarios before).
* ``reflex-push-large``: the reflex at its defaults (20 N along x, y on the f_ext filtered with
  T_f = 10 ms) and pushes of 40-60 N for 0.1-0.3 s, horizontal: a firm shove of the arm by hand,
  a third of ISO/TS 15066's quasi-static contact limits for hand and arm (140-160 N), up to
  MAX_PUSH_N; as long as the scenarios' pushes, so the 0.5 s hold outlasts every one. Along its
  larger horizontal axis a push of 40 N or more has at least 40 / sqrt(2) = 28 N, past the 20 N of
  x and y whatever its direction, when nothing else holds the tool. One push during the search,
  one during the insertion. Checked with 5 oracle runs (usb T3 s1001, peg-lt T1 s103,
  screw-small T3 s1000, screw-big T1 s104; seeds drawn from the tuning seeds 101-105 and
  1000-1002 for their spread of draws): the searches of usb and peg-lt, pressed at 1.5-2 N, let a
  42-47 N push through (filtered f_ext up to 41-44 N) and the reflex trips 11-19 ms after it starts;
  a search declares no ``recover``, so those runs end as ``reflex``. The screws' bit sits in the
  head's recess, which takes 41-60 N pushes in find_screw and screw (filtered f_ext at most 3 N):
  no trip in 2 runs. Pushes of 40-60 N during plug, insert or screw alone tripped 1 of 5 such runs
  (usb T1, peg-lt T3, peg-ht T1, screw-small T1, screw-big T3; the one at peg-lt T3, where the peg
  was not yet in the hole): the part's walls take the push, and the robot senses little of it.
* ``contact-and-screw``: a 10-30 N push during establish contact (0.1-0.4 s in, as the others),
  a 1 mm fixture shift during the search and a 10-30 N push during the insertion (for the screws:
  find_screw and screw), each as in ``shift-search-1mm`` and ``push-insert``. Checked with 3 oracle
  runs: screw-small T3 s102 as defined (the push 0.33 s into establish contact's 1.45 s, the shift
  0.20 s into find_screw), and a first draft with the contact push 0.5-0.9 s in at screw-big T1
  s104 (0.75 s into 1.78 s) and screw-small T3 s102 (0.81 s into 1.44 s); every disturbance
  started inside its BO. In all three the screw failed at find_screw's 3 s
  timeout: the push leaves the tool off its line after it ends, by the force integral of
  establish contact (K_i 0.5 times the push's impulse, 25 N x 0.14 s, over 700 N/m: 2.5 mm; 2.4 mm
  measured at touch-down), outside the 1.7 mm the head's recess captures, and find_screw declares
  no ``recover``; the screw BO's push is met only in runs whose contact push was short and weak.

``python -m blendctl.experiments.scenarios NAME`` prints a scenario's overrides, one a line.
"""

from __future__ import annotations

import sys

_SEARCH = "[find_socket, find_hole, find_screw]"
_INSERT = "[plug, insert, screw]"
_CONTACT = "establish_contact"
_RECOVERY_ON = "simulation.recovery=true"
_REFLEX_ON = "simulation.reflex={}"


def _shift_item(during: str, distance_m: float, after_s: str = "[0.1, 0.4]") -> str:
    return (
        f"{{kind: fixture_shift, during: {during}, after_s: {after_s}, "
        f"distance_m: [{distance_m}, {distance_m}]}}"
    )


def _push_item(
    during: str, after_s: str = "[0.1, 0.4]", force_n: str = "[10, 30]", duration_s: str = "[0.1, 0.3]"
) -> str:
    return (
        f"{{kind: push, during: {during}, after_s: {after_s}, force_n: {force_n}, duration_s: {duration_s}}}"
    )


def _disturbances(*items: str) -> str:
    return f"simulation.disturbances=[{', '.join(items)}]"


def _shift(during: str, distance_m: float) -> str:
    return _disturbances(_shift_item(during, distance_m))


def _push(during: str) -> str:
    return _disturbances(_push_item(during))


SCENARIOS: dict[str, tuple[str, ...]] = {
    "recovery-on": (_RECOVERY_ON,),
    "shift-search-1mm": (_RECOVERY_ON, _shift(_SEARCH, 0.001)),
    "shift-search-2mm": (_RECOVERY_ON, _shift(_SEARCH, 0.002)),
    "shift-insert-1mm": (_RECOVERY_ON, _shift(_INSERT, 0.001)),
    "shift-insert-2mm": (_RECOVERY_ON, _shift(_INSERT, 0.002)),
    "push-search": (_RECOVERY_ON, _push(_SEARCH)),
    "push-insert": (_RECOVERY_ON, _push(_INSERT)),
    # pushes a collision reflex trips on when nothing holds the tool (the docstring): 40-60 N
    # during the search, and again during the insertion
    "reflex-push-large": (
        _RECOVERY_ON,
        _REFLEX_ON,
        _disturbances(
            _push_item(_SEARCH, force_n="[40, 60]"),
            _push_item(_INSERT, force_n="[40, 60]"),
        ),
    ),
    # a push while the tool comes down to the part, then a bump of the part in the search and a
    # push in the insertion (for the screws: find_screw and screw), as shift-search-1mm, push-insert
    "contact-and-screw": (
        _RECOVERY_ON,
        _disturbances(
            _push_item(_CONTACT),
            _shift_item(_SEARCH, 0.001),
            _push_item(_INSERT),
        ),
    ),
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
