# yaml-language-server: $schema=./recipe.schema.json
# screw-small: Experiment III of the paper with an M4x12 socket-head screw (pitch 0.7 mm) that
# is started in its tapped hole with 6 mm of thread still to drive, and a push-to-trigger
# screwdriver with a 3 mm hex bit that runs only while pushed with >= 25 N.
# BOs: move-to-pose, establish contact, find the screw head, screw-drive (Table I BO1, BO2, BO5, BO7).
name: screw-small
description: Move above an M4 screw, touch its head, centre the bit in its recess, drive it until seated.
tool: screwdriver
fixture: screw_m4
positions:
  # Paper Sec. III.B: x_A, x_B = position [m] + vector part of the tool-down quaternion. The
  # position is the top centre of the screw head at the start (the fixture's feature).
  A: [0.465, -0.156, 0.094, 0.962, -0.275, -0.002]
  B: [0.381, 0.192, 0.025, 0.955, -0.297, -0.003]
  training:
    # Around A and B, bracketing them in x (0.33-0.50 m), y (-0.20-0.25 m) and height
    # (23-140 mm), each at least 5 cm from both (min_separation_m); A-side poses take A's tool
    # orientation, B-side ones B's. Heights >= 22 mm + the 0.5 mm height tolerance, so a 20 mm
    # deep hole and its floor fit above the table; B's 25 mm is close to that floor already.
    # Chosen from the workspace alone, before any run (the same five for every process).
    T1: [0.42, 0.08, 0.04, 0.955, -0.297, -0.003]
    T2: [0.36, -0.10, 0.08, 0.960, -0.285, -0.002]
    T3: [0.50, -0.20, 0.023, 0.962, -0.275, -0.002]
    T4: [0.43, -0.11, 0.14, 0.962, -0.275, -0.002]
    T5: [0.33, 0.25, 0.05, 0.955, -0.297, -0.003]
  min_separation_m: 0.05
# Baseline thresholds (termination.baseline, hard switch) are tuned once at position A on the
# tuning seeds 101-105 by `python scripts/tune_baseline.py` (its docstring says how); the values
# below are its output (`--check` reproduces them). They are not ground-truth definitions: the
# fixture's true height differs from the believed one by up to 0.5 mm per trial, and the tool's
# length and load from their model. The move-to-pose threshold is its condition's tolerance.
bos:
  - kind: move_to_pose
    gains:  # Table I, BO1
      stiffness: [700, 700, 700, 50, 50, 50]
      damping: critical
      force_p: 0.5
      force_i: 0.5
    offset_m: [0.0, 0.0, 0.015]   # 15 mm above the head
    duration_s: 3.0
    termination:
      # 0.5 mm, not touch's 2 mm: establish contact descends from wherever this BO ends, and
      # the head's conical recess captures the bit only within 1.7 mm of the screw axis, 1 mm
      # of which the fixture offset may already use.
      # The 0.5 mm bounds the lateral error only: the height may sag or rise by up to ~1 mm
      # when the tool-load model is 10 % off (0.06 kg x g / 700 N/m), which the descent absorbs.
      condition:
        {kind: pose_reached, tolerance_m: 0.0005, tolerance_z_m: 0.002, tolerance_rad: 0.05, max_speed_m_s: 0.005}
      baseline: {axis: xy, relative_to: target, op: below, value_m: 0.0005}
    timeout_s: 6.0
    # no recover: the first BO, a pose move in free space (no contact is planned before it ends).
    # There is no earlier BO to go back to (a recovery returns to an earlier one), and a move that
    # times out met what the same move from the same start would meet again (the arm blocked, the
    # pose out of reach). Every recovery below comes back here; a timeout then ends the run.
  - kind: establish_contact
    gains:  # Table I, BO2
      stiffness: [700, 700, 700, 50, 50, 50]
      damping: critical
      force_p: 0.5
      force_i: 0.5
    # 10 mm/s, half of touch's: the bit lands on the head's steep cone, whose normal force at
    # impact is ~1.7x the vertical one (impacts at 20-25 mm/s reached 60-100 N).
    approach_speed_m_s: 0.01
    max_travel_m: 0.03
    termination:
      learned: {model: establish_contact, threshold: 0.90, moving_average: 2}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.00044}
    timeout_s: 5.0
    # no recover: a timeout here is a descent that never ended: the reference goes straight down
    # 30 mm from the approach (15 mm past the believed surface) and no end came (no part
    # below, or for the baseline a part higher than its threshold). Going back to move_to_pose
    # repeats the same descent from the same pose onto the same part, which ends the same way; no
    # disturbance of the shipped scenarios acts during it. An early (wrong) end is not this BO's
    # failure but the next one's: find_screw then presses from wherever the bit is (in the air it
    # sinks onto the head); a bit that never settles in the recess times out and goes back to
    # move_to_pose (its recover).
  - kind: find_screw
    gains:
      # Table I gives BO5 no stiffness. xy 100 N/m: compliant enough that the head's conical
      # recess (55 deg, steeper than the friction cone) slides the bit to the screw axis from
      # a landing up to 1.7 mm off (the spring resists with <= 0.17 N against ~1.8 N of slope
      # force at 10 N), yet it keeps the bit from wandering. z 0: pure force control of the
      # press. The damping floors (xy 200, z 600 Ns/m, above critical for these springs) slow
      # the slide down the cone to ~15-25 mm/s, so the bit does not hit the centre hard.
      # Rotation 50 Nm/rad as BO1/BO2 keeps the bit upright.
      stiffness: [100, 100, 0, 50, 50, 50]
      damping: critical
      min_damping: [200, 200, 600, 0, 0, 0]
      force_p: 0.5   # Table I
      force_i: 0.5   # Table I
    force_n: 10.0       # below the driver's 25 N trigger: align first, do not spin on the cone
    force_ramp_s: 0.2
    termination:
      # No Table II model (the paper could not learn screw-head alignment, Sec. IV.C).
      condition: {kind: settled, duration_s: 0.4, max_speed_m_s: 0.002}
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.00167}
    timeout_s: 3.0
    # A find_screw that times out goes back to the approach above the believed head (twice at most)
    # and lands again. Physics: the bit is pressed at 10 N on a 100 N/m x/y spring at the xy where
    # it started; the head's cone captures it within 1.7 mm of the axis and settles it there in well
    # under the 3 s timeout. A timeout means it never settled in the recess: a push (10-30 N for
    # 0.1-0.3 s against 100 N/m and 200 Ns/m, up to ~45 mm unless the recess holds it) threw it
    # off the head, or it landed off the cone. Pressing on from there cannot bring it back (this
    # BO does not search); the approach re-aims at the believed head. Only the timeout: the bit
    # gains at most the cone's ~1.7 mm of depth and then stops by design (settled is its end), so
    # no depth is no sign of a stall.
    # Checked, not tuned, at the training positions T1-T5 only (push-search overrides, oracle):
    # seeds 1000-1001 10 of 10 and seed 1007 (29 N for 0.29 s) 5 of 5 completed before and after;
    # no find_screw failed (the pressed recess held the bit), so the recovery was not exercised.
    # Used only with simulation.recovery: true (off, the BO fails on its timeout alone).
    recover: {back_to: move_to_pose, when: [timeout], max_tries: 2}
  - kind: screw
    gains:
      # Table I gives BO7 no stiffness. z 0: the driver is pushed with a constant force and the
      # bit follows the screw down (7 mm/s) without a position spring pulling it back. xy 500
      # N/m holds the bit where find-screw centred it (the cone keeps it there). Rotation 50
      # Nm/rad as BO1/BO2: the driver's reaction torque (0.15 Nm running, 1.5 Nm at the
      # clutch) twists the tool by at most 0.03 rad, well inside the wrist's 12 Nm.
      stiffness: [500, 500, 0, 50, 50, 50]
      damping: critical
      min_damping: [0, 0, 40, 0, 0, 0]
      force_p: 0.5   # Table I
      force_i: 0.5   # Table I
    force_n: 35.0       # constant push, 10 N above the 25 N trigger of the driver
    force_ramp_s: 0.3
    termination:
      learned: {model: screw_driving, threshold: 0.90, moving_average: 4}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.00850}
    timeout_s: 4.0
    # A screw that times out goes back to the approach above the believed head (twice at most),
    # lands, settles the bit and drives again. Physics: pushed at 35 N, the driver runs and the
    # screw goes down at ~7 mm/s, its 8.5 mm in about 1.2 s, well inside the 4 s
    # timeout. A timeout means the bit is not driving it: a wrong end of find_screw left it beside
    # the recess, or it cammed out. From the approach the bit lands on the head again; a screw that
    # did go in is lower, which establish contact absorbs (it descends until contact). Only the
    # timeout: a seated screw stops going down too, so no depth does not tell a stalled bit from a
    # finished screw whose end the detector has yet to see. Not exercised at the training
    # positions in push-search (no pushes act during this BO); declared from the physics above.
    # Used only with simulation.recovery: true (off, the BO fails on its timeout alone).
    recover: {back_to: move_to_pose, when: [timeout], max_tries: 2}
blending: {duration_s: 0.5, sharpness: 10.0}
tank: {initial_j: 1.0, cap_j: null}
simulation:
  dt_s: 0.001
  # Learned switching: the detector runs every 20 steps (50 Hz). One BiLSTM call on the 500 x 32
  # window costs ~3.5 ms on one core (blendctl/memory/detector.py), so 100 Hz would add ~350 us
  # to every ~120 us step while a detector is active; 50 Hz keeps the loop above 4x real time.
  detector_every_n_steps: 20
  noise:
    # Panda joint encoders (absolute, link side): quantisation and jitter of q about 1e-5 rad;
    # q_dot is libfranka's filtered derivative, a few 1e-4 rad/s of noise at standstill.
    joint_position_rad: 1.0e-5
    joint_velocity_rad_s: 5.0e-4
    joint_torque_nm: 0.02      # link-side torque sensors
    wrench_force_n: 0.1
    wrench_torque_nm: 0.01
  # Per-trial uncertainty (blendctl/trial.py), each magnitude named after the real tolerance
  # it stands for; none was chosen for its effect on success.
  randomisation:
    # The tapped part is located on dowel pins: hole pattern and part location put the M4
    # screw up to 1 mm from the taught position.
    fixture_offset_m: 0.001
    # --- the cell: the same tolerances for every process ---
    # Height: the fixture block machined to ISO 2768-m (+-0.2 mm at 30-120 mm), the fixture
    # plate's flatness and the robot-to-table calibration add a few tenths: +-0.5 mm.
    fixture_height_m: 0.0005
    # Yaw: the fixture set against a stop on the plate, not dowel-pinned: +-1 deg.
    fixture_yaw_rad: 0.017
    # Tilt: ISO 2768-H perpendicularity, 0.2 mm over 100 mm, of the block and its plate: 2 mrad.
    fixture_tilt_rad: 0.002
    # The tool in a gripper / tool changer: TCP length known to +-0.5 mm (touch-off calibration).
    tool_length_m: 0.0005
    # Load identification (a CAD mass and centre of mass entered as the end-effector load):
    # mass +-10 %, centre of mass +-5 mm per axis.
    tool_mass_fraction: 0.1
    tool_com_m: 0.005
    # Steel bit on a steel socket-head: dry steel on steel.
    friction: [0.8, 1.0]
    start_joint_spread_rad: 0.02
