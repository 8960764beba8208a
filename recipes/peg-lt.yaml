# yaml-language-server: $schema=./recipe.schema.json
# peg-lt: paper Experiment I with the low-tolerance peg (Ø6 mm, 29.91 mm long, clearance
# < 0.03 mm; hole Ø6.03 mm, 20 mm deep, 1 mm x 45 deg chamfer: blendctl/sim/fixtures/peg.py).
# BO sequence of Sec. III.B.1: move-to-pose, establish contact, find hole, insert.
#
# Baseline thresholds (termination.baseline, hard switch) are tuned once at position A on the
# tuning seeds 101-105 by `python scripts/tune_baseline.py` (its docstring says how); the values
# below are its output (`--check` reproduces them). They are not ground-truth definitions: the
# fixture's true height differs from the believed one by up to 0.5 mm per trial.
name: peg-lt
description: Low-tolerance peg-in-hole (Ø6 mm, 0.03 mm clearance) with spiral search and insertion.
tool: peg_6mm
fixture: peg_hole_6mm
positions:
  # Paper Sec. III.B: x_A, x_B = hole-mouth position [m] + vector part of the tool-down quaternion.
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
bos:
  - kind: move_to_pose
    gains:  # Table I, BO1
      stiffness: [700, 700, 700, 50, 50, 50]
      damping: critical
      force_p: 0.5
      force_i: 0.5
    offset_m: [0.0, 0.0, 0.015]   # 15 mm above the believed hole mouth
    duration_s: 3.0
    termination:
      condition: {kind: pose_reached, tolerance_m: 0.002, tolerance_rad: 0.05, max_speed_m_s: 0.01}
      baseline: {axis: xyz, relative_to: target, op: below, value_m: 0.002}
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
    approach_speed_m_s: 0.01
    max_travel_m: 0.03
    termination:
      learned: {model: establish_contact, threshold: 0.90, moving_average: 2}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: 0.00003}
    timeout_s: 5.0
    # no recover: a timeout here is a descent that never ended: the reference goes straight down
    # 30 mm from the approach (15 mm past the believed surface) and no end came (no part
    # below, or for the baseline a part higher than its threshold). Going back to move_to_pose
    # repeats the same descent from the same pose onto the same part, which ends the same way; no
    # disturbance of the shipped scenarios acts during it. An early (wrong) end is not this BO's
    # failure but the next one's: the search then presses down from wherever the tool is (in the
    # air it sinks onto the part) and, if it never meets the mouth, times out and goes back to
    # move_to_pose (its recover).
  - kind: find_hole
    # Table I, BO4. z is force-controlled (K_z = 0), so critical damping gives D_z = 0: the floor
    # of 1000 Ns/m keeps the drop into the chamfer slow (2 N / 1000 Ns/m = 2 mm/s), so the peg is
    # at most ~1.5 mm deep when the blend into insert has lowered the 50 Nm/rad tilt stiffness
    # (deeper, the pose's 0.004-0.006 rad tilt no longer fits the bore and it jams).
    # force_integral_limit 0.3 N: (5) also acts in x and y with f_d = 0, where it opposes the sliding
    # friction; an unbounded integral would stall the spiral.
    gains:
      stiffness: [700, 700, 0, 50, 50, 50]
      damping: critical
      min_damping: [0, 0, 1000, 0, 0, 0]
      force_p: 0.5
      force_i: 0.5
      force_integral_limit: 0.3
    # 2 N press, by rule, not by trial: twice the 1 N contact level (a clear contact through the
    # f_ext noise), and no more, since the tip lags the 700 N/m spiral reference by friction,
    # (1.5 mu f + 0.3 N) / K: 1.7-2.6 mm at mu 0.3-0.5, well inside the 6 mm reach. History: an
    # earlier session lowered it from 3 N after a baseline miss at B; the rule above gives the
    # same value without that run, and it was checked, not tuned, at the training positions T1-T3
    # on seeds 1000-1003 (oracle 12/12 for each peg).
    # Pitch 1 mm < the 2 mm capture diameter of the chamfer; 6 mm radius covers the 3 mm offsets.
    force_n: 2.0
    force_ramp_s: 0.3
    pitch_m: 0.001
    speed_m_s: 0.004
    max_radius_m: 0.006
    termination:
      learned: {model: find_hole, threshold: 0.90, moving_average: 2}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.00043}
    timeout_s: 40.0
    # A search that times out goes back to the approach above the believed hole (twice at most),
    # then touches down and searches again from the believed pose, as the push-in BO after it does.
    # Only the timeout: no_progress measures the depth the tip gains at full force, and a search
    # presses on the flat at one height until it meets the hole, so "no depth" is its normal
    # state, not a stall. The timeout stays 40 s (the default protocol is unchanged): the spiral
    # covers its 6 mm radius in pi R^2 / (pitch v) = 28.3 s and then circles at
    # that radius, 9.4 s a turn, so 40 s is the whole spiral and 1.2 turns at its edge: a
    # tool that is still on the spiral and has not met the hole by then will not. A retry costs at
    # most 6 + 5 + 40 s and three blends.
    # The miss, from the physics of a push: 10-30 N for 0.1-0.3 s (up to 9 N s) against the
    # 700 N/m x/y spring throws the peg centimetres off the spiral, where it stays: at T1 seed
    # 1007 (29 N for 0.29 s, peg-lt) it came to rest ~28 mm off the hole and sank slowly (1 mm in
    # 5 s) while the spiral circled the mouth for the whole 40 s. Lifting to the approach frees
    # it.
    # Checked, not tuned, at the training positions T1-T5 only (push-search overrides, oracle):
    # seeds 1000-1001 (pushes of 11-12 N for 0.13-0.15 s) 10 of 10 completed before and after,
    # no search failed; seed 1007 (the strongest push drawn for seeds 1000-1029) 1 of 5 before,
    # 5 of 5 after (T1-T4 each with one recovery, about 51 s). No run at A or B chose this.
    # Used only with simulation.recovery: true (off, the BO fails on its timeout alone).
    recover: {back_to: move_to_pose, when: [timeout], max_tries: 2}
  - kind: insert
    # BO6 has no stiffness in Table I. Chosen: xy 200 N/m, a soft centring spring (a 1 mm offset
    # of the start from the hole axis costs 0.2 N of wall load); z 0, pure force control of
    # force_n with a 1000 Ns/m damping floor (8 N -> at most 8 mm/s, no impact at the floor);
    # rotation 5 Nm/rad so the peg can straighten into the vertical bore from the pose's
    # 0.004-0.006 rad tilt with ~0.02 Nm (50 Nm/rad would wedge it between the walls).
    # Wiggle 0.002 rad at 0.5 Hz: about the tilt the bore allows at full depth; faster or larger
    # wiggles drive the peg's rotational inertia into the walls (impacts of tens of N).
    gains:
      stiffness: [200, 200, 0, 5, 5, 5]
      damping: critical
      min_damping: [0, 0, 1000, 0, 0, 0]
      force_p: 0.5
      force_i: 0.5
    force_n: 8.0
    force_ramp_s: 0.3
    depth_m: 0.020
    wiggle: {amplitude_rad: 0.002, frequency_hz: 0.5}
    termination:
      learned: {model: insert, threshold: 0.80, moving_average: 8}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.01990}
    timeout_s: 15.0
    # No progress, from the physics of the push: at full force the damping floor lets the peg go
    # down at up to 8 N / 1000 Ns/m = 8 mm/s; a peg in the bore keeps going down, one on the flat
    # beside the hole does not move down at all. 2 mm in 2 s (1 mm/s) tells the two apart and
    # gives the detector 2 s after the peg reaches the floor.
    # Not found by trial: no run at any position was used to choose 2 mm, 2 s or max_tries.
    # Used only with simulation.recovery: true (off, the BO fails on its timeout alone).
    no_progress: {min_depth_m: 0.002, window_s: 2.0}
    # A peg that stalled goes back to the approach above the believed hole (twice at most), then
    # touches down and searches again: a peg pushed over, wedged, or left on the flat by a wrong
    # switch is freed by lifting, and the new search starts where the first one did (the usb
    # recipe's plug says why a search restarted from where the tool is can miss). Checked, not
    # tuned, at the training positions T1-T5 only (seeds 1000-1002, usb and both pegs, push
    # scenarios): back to the search completed 39 of 45 pushed oracle runs and 20 of 45 learned
    # runs pushed during the search; back to the approach 45 and 34. No run at A or B chose this.
    recover: {back_to: move_to_pose, when: [timeout, no_progress], max_tries: 2}
blending: {duration_s: 0.5, sharpness: 10.0}
# Paper Fig. 5: E_tank(0) = 1 J, no cap; it holds. Measured (10 trials x A/B x oracle/baseline):
# the low point, 0.53-0.67 J left, is always in move-to-pose (the arm's kinetic energy, given back
# as it brakes); the spiral under contact drains at most 0.035 J (friction work) and the insertion
# at most 0.021 J (f_d times depth against damping and wall friction).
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
    # The hole block is clamped by hand against a stop on the plate: its true position is up to
    # 3 mm from the taught one (beyond the chamfer's 1 mm capture radius, so the spiral searches).
    fixture_offset_m: 0.003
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
    # Machined steel peg in a steel/aluminium block, dry to lightly oiled (the 700 N/m spiral
    # cannot drag a pressed peg at mu >= ~0.7: friction plus the force loop exceed K r).
    friction: [0.3, 0.5]
    start_joint_spread_rad: 0.02
