# yaml-language-server: $schema=./recipe.schema.json
# touch: the shortest real process. Move above the execution position, then establish
# contact with the plate's surface under unified force-impedance control (Table I BO1, BO2).
name: touch
description: Move to a pose above the plate, then establish contact with its surface.
tool: peg_6mm
fixture: plate
positions:
  # Paper Sec. III.B: x_A, x_B = position [m] + vector part of the tool-down quaternion.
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
    offset_m: [0.0, 0.0, 0.03]   # 3 cm above the surface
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
    approach_speed_m_s: 0.02
    max_travel_m: 0.05
    termination:
      learned: {model: establish_contact, threshold: 0.90, moving_average: 2}  # Table II
      baseline: {axis: z, relative_to: position, op: below, value_m: 0.0005}
    timeout_s: 5.0
    # no recover: the last BO, whose end (the contact itself) the referee judges; no later BO
    # finds a wrong end. A timeout is a descent of 50 mm (20 mm past the believed plate) that never
    # ended: going back to move_to_pose repeats the same descent onto the same plate.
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
    # A flat plate: its xy position does not matter to touching it.
    fixture_offset_m: 0.0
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
    friction: [0.8, 1.0]
    start_joint_spread_rad: 0.02
