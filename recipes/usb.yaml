# yaml-language-server: $schema=./recipe.schema.json
# usb: Experiment II of the paper (Sec. III.B.2). A USB-A plug on the flange is plugged into a
# socket and unplugged again: move-to-pose, establish contact, find socket, plug, unplug
# (Table I BO1, BO2, BO3, BO8, BO9). The socket (sim/fixtures/usb.py) has the 0.25/0.30 mm
# per-side clearance of a real USB-A receptacle, a 1 mm 45-degree lead-in and two spring
# latching tabs (about 15 N to plug and 15 N to unplug at retention 1, within USB 2.0's limits).
name: usb
description: Plug a USB-A plug into its socket and unplug it again (paper Experiment II).
tool: usb_plug
fixture: usb_socket
positions:
  # Paper Sec. III.B: x_A, x_B = socket-mouth position [m] + vector part of the tool-down quaternion.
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
    offset_m: [0.0, 0.0, 0.01]   # 1 cm above the believed socket mouth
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
    approach_speed_m_s: 0.005   # slow: the arm's large effective mass makes landing at speed a spike
    max_travel_m: 0.03
    termination:
      learned: {model: establish_contact, threshold: 0.90, moving_average: 2}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.00015}
    timeout_s: 6.0
    # no recover: a timeout here is a descent that never ended: the reference goes straight down
    # 30 mm from the approach (20 mm past the believed surface) and no end came (no part
    # below, or for the baseline a part higher than its threshold). Going back to move_to_pose
    # repeats the same descent from the same pose onto the same part, which ends the same way; no
    # disturbance of the shipped scenarios acts during it. An early (wrong) end is not this BO's
    # failure but the next one's: the search then presses down from wherever the tool is (in the
    # air it sinks onto the part) and, if it never meets the mouth, times out and goes back to
    # move_to_pose (its recover).
  - kind: find_socket
    gains:  # Table I, BO3; z is force-controlled (K_z = 0), so it gets a damping floor
      stiffness: [450, 450, 0, 10, 10, 8]
      damping: critical
      min_damping: [0, 0, 150, 0, 0, 0]
      force_p: 0.5
      force_i: 0.5
      # small anti-windup bound: with f_d = 0 in x/y the integral of (5) would otherwise
      # build up against the sliding friction and cancel the spiral's spring force
      force_integral_limit: 0.5
    force_n: 1.5           # light press: drops into the lead-in, little friction to drag
    force_ramp_s: 0.3
    pitch_m: 0.0015        # below the ~2.5 mm capture width of the lead-in
    speed_m_s: 0.005       # slow, "to avoid missing the socket" (Sec. IV)
    max_radius_m: 0.007    # 2.5 mm fixture offset + landing error + the ~4 mm friction lag of the spring
    termination:
      learned: {model: find_socket, threshold: 0.85, moving_average: 3}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.00127}
    timeout_s: 40.0
    # A search that times out goes back to the approach above the believed mouth (twice at most),
    # then touches down and searches again from the believed pose, as the push-in BO after it does.
    # Only the timeout: no_progress measures the depth the tip gains at full force, and a search
    # presses on the flat at one height until it meets the mouth, so "no depth" is its normal
    # state, not a stall. The timeout stays 40 s (the default protocol is unchanged): the spiral
    # covers its 7 mm radius in pi R^2 / (pitch v) = 20.5 s and then circles at
    # that radius, 8.8 s a turn, so 40 s is the whole spiral and 2.2 turns at its edge: a
    # tool that is still on the spiral and has not met the mouth by then will not. A retry costs at
    # most 6 + 6 + 40 s and three blends.
    # The miss, from the physics of a push: 10-30 N for 0.1-0.3 s (up to 9 N s) against the
    # 450 N/m x/y spring throws the plug centimetres off the spiral, and friction holds it where
    # it lands: at T1 seed 1007 (29 N for 0.29 s, in the blend into the search) the plug went
    # 46 mm off and came to rest 26 mm off the mouth, hooked over the housing's side (its tip
    # 6 mm below the top face) and pressed against it by the spring (~12 N), for the whole 40 s
    # while the spiral circled the mouth.
    # Checked, not tuned, at the training positions T1-T5 only (push-search overrides, oracle):
    # seeds 1000-1001 (pushes of 11-12 N for 0.13-0.15 s) 10 of 10 completed before and after,
    # no search failed; seed 1007 (the strongest push drawn for seeds 1000-1029) 1 of 5 before:
    # at T1-T4 the search timed out, the recovery started, and move_to_pose timed out, its
    # straight line from the hooked plug to the approach dragging the plug into the housing's side
    # (700 N/m x 26 mm ~ 18 N into the wall, whose friction held against the ~8 N lift). Since a
    # recovery's move-to-pose first rises straight up to the approach height (blendctl/control/
    # bos.py, move_to_pose), seed 1007 completes 5 of 5 at T1-T5 (T1-T4 with one recovery each).
    # Used only with simulation.recovery: true (off, the BO fails on its timeout alone).
    recover: {back_to: move_to_pose, when: [timeout], max_tries: 2}
  - kind: plug
    gains:
      # Table I gives BO8 no stiffness. z is left to the force (K_z = 0, damped by the floor)
      # so the push is exactly f_d; x/y at 300 N/m hold the found position yet let the lead-in
      # and the walls centre the plug (1 mm costs only 0.3 N); 20 Nm/rad about x/y carries the
      # wiggle, about z keeps the yaw within the 0.3 mm clearance.
      stiffness: [300, 300, 0, 20, 20, 20]
      damping: critical
      min_damping: [0, 0, 2500, 0, 0, 0]
      force_p: 0.5
      force_i: 0.5
      force_integral_limit: 1.0   # limits the extra push when the latch gives way
    # from the socket's physics, not from trials: the largest insertion peak over the
    # retention range (20.6 N at retention 1.3, tests/test_fixture_usb.py) plus the tabs' 3.1 N
    # drag (the walls and the wiggle add friction at the crest too) plus about 15 % for the
    # force control's error; still below the 35 N a USB 2.0 receptacle may demand (Table 6-7).
    # Checked, not tuned, at the training positions T1-T4 on seeds 1000-1002 with the retention
    # pinned at 0.75 and at 1.3 (oracle 24/24), never at A or B.
    force_n: 28.0
    force_ramp_s: 0.5
    depth_m: 0.014
    wiggle: {amplitude_rad: 0.005, frequency_hz: 2.0}   # within the 0.02 rad the clearance allows
    termination:
      learned: {model: plug, threshold: 0.80, moving_average: 8}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: -0.01165}
    timeout_s: 15.0
    # No progress, from the physics of the push: at full force (after the ramp) the damping
    # floor lets the plug go down at up to 28 N / 2500 Ns/m = 11 mm/s, and the latch's peak is
    # below the push (see force_n), so a plug in the mouth keeps going down; one resting on the
    # board beside the mouth does not move down at all. 2 mm in 2 s (1 mm/s, a tenth of the free
    # speed) tells the two apart, and gives the detector 2 s after the plug bottoms out.
    # Not found by trial: no run at any position was used to choose 2 mm, 2 s or max_tries.
    # Used only with simulation.recovery: true (off, the BO fails on its timeout alone).
    no_progress: {min_depth_m: 0.002, window_s: 2.0}
    # A plug that stalled goes back to the approach above the believed mouth (twice at most), then
    # touches down and searches again. Physics: a push or a wrong switch can leave the plug pressed
    # on the board away from the mouth, where the friction of the full push (28 N at the recipe's
    # mu 0.3-0.5: 8-14 N) holds it against the 300 N/m x/y spring up to 3-5 cm off; a search
    # restarted from there circles the wrong spot, and a jammed plug stays jammed. Lifting first
    # frees it, and the new search starts where the first one did. Checked, not tuned, at the
    # training positions T1-T5 only (seeds 1000-1002, usb and both pegs, the push scenarios of
    # blendctl/experiments/scenarios.py): back to the search completed 39 of 45 pushed oracle runs
    # and 20 of 45 learned runs pushed during the search; back to the approach 45 and 34. No run
    # at A or B chose this.
    recover: {back_to: move_to_pose, when: [timeout, no_progress], max_tries: 2}
  - kind: unplug
    gains:
      # Table I gives BO9 no stiffness. K_z = 0: a z spring would pull the plug back towards
      # where the BO started (inside the socket); x/y/rotations as for plug, to pull straight.
      stiffness: [300, 300, 0, 20, 20, 20]
      damping: critical
      min_damping: [0, 0, 1000, 0, 0, 0]
      force_p: 0.5
      force_i: 0.5
      force_integral_limit: 5.0
    # peak of the pulse, from the socket's physics, not from trials: about 1.5 x the largest
    # extraction peak over the retention range (20.6 N at retention 1.3,
    # tests/test_fixture_usb.py), so each pulse stays above the latch for about 0.2 s (checked
    # with the plug force above, at the training positions only)
    pull_force_n: 30.0
    period_s: 1.0
    duty: 0.6
    termination:
      condition: {kind: risen_above, height_m: 0.005}   # no Table II model: plug 5 mm out
      baseline: {axis: z, relative_to: position, op: above, value_m: 0.00109}
    timeout_s: 10.0
    # no recover: the last BO, with the plug latched in the socket. Every earlier BO starts from
    # outside it, and none pulls harder: move_to_pose's 700 N/m spring pulls at most ~17 N from the
    # full depth (14 mm + the 10 mm offset) against unplug's own 30 N pulses. A timeout means the
    # latch held the plug through ten pulses, which a retry of the same pulses would not change.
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
    # The socket sits on a board held in a fixture: its mouth up to 2.5 mm from the taught one.
    fixture_offset_m: 0.0025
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
    # Plated-steel plug shell on a plastic housing: dry steel-on-nylon/PBT is about 0.3-0.4.
    friction: [0.3, 0.5]
    # factor on the socket tabs' spring (sim/fixtures/usb.py): real Standard-A receptacles
    # differ by make, lot and wear, and the USB 2.0 specification (sec. 6.7, Table 6-7) only
    # bounds them: insertion <= 35 N, extraction >= 10 N. 0.75-1.3 gives 11.5-20.6 N in and
    # out (tests/test_fixture_usb.py), every draw a receptacle within both limits with margin
    retention_scale: [0.75, 1.3]
    start_joint_spread_rad: 0.02
