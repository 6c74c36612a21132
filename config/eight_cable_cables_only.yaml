# The eight-cable suspended robot of config/eight_cable_robot.yaml calibrated from its cables
# alone: no inclinometer (both inclinometer topics ""), as redundant robots often are (eight
# cables give each rest pose two readings more than its six unknowns). A ROS 2 params file
# for node `cable_calibration` (cable_calibration.model.eight_cable_robot: a 4 x 3 x 3 m
# frame, two pulleys of 40 mm at each top corner, 200 kN cables, a 20 kg box platform).
# Without a gravity sensor frame A's tilt and frame B's rotation are the convention's:
# A's xy plane holds a1, a3 and a5, B's b1, b3 and b5 (x toward b3). Units: metres, radians, kilograms, newtons, seconds. Write doubles with a
# decimal point. Cable numbers are 1-based.
cable_calibration:
  ros__parameters:
    robot:
      name: "eight_cable_cables_only"  # a saved state of another robot name is refused
      cable_joints: ["cable_1", "cable_2", "cable_3", "cable_4", "cable_5", "cable_6", "cable_7", "cable_8"]  # JointState names, cable order
      swivel_joints: [""]            # JointState names of the pulleys' swivel encoders, cable order; [""]: none
      home_depth: 1.8                # m, platform centroid under the pulleys' centroid at home
      home_yaw: 0.0                  # rad about the vertical
      mass: 20.0                      # kg, platform mass (static tensions)
      center_of_mass: [0.2, -0.15, 0.025]  # m, in frame B
      tension_min: 5.0                # N, some distribution of tensions at least this ...
      tension_max: 1500.0             # N, ... and at most this must hold the platform
      cable_stiffness: [200000.0, 200000.0, 200000.0, 200000.0, 200000.0, 200000.0, 200000.0, 200000.0]  # N, EA per cable (polymer cable)
    nominal:
      # frame A: origin at a1, x toward a3, a5 in the xy plane; a_i where each cable meets its pulley, m
      base_attachments: [0.0, 0.0, 0.0,  -0.12, 0.12, 0.0,  3.76, 0.0, 0.0,  3.88, 0.12, 0.0,  3.76, 3.0, 0.0,  3.88, 2.88, 0.0,  0.0, 3.0, 0.0,  -0.12, 2.88, 0.0]
      # frame B: b1 at its origin, x toward b3, b5 in the xy plane, m
      platform_attachments: [0.0, 0.0, 0.0,  0.4, -0.3, 0.25,  0.4, 0.0, 0.0,  0.0, -0.3, 0.25,  0.4, -0.3, 0.0,  0.0, 0.0, 0.25,  0.0, -0.3, 0.0,  0.4, 0.0, 0.25]
      cable_offsets: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # m, true length = encoder reading + offset
      pulley_radii: [0.04, 0.04, 0.04, 0.04, 0.04, 0.04, 0.04, 0.04]   # m, swivelling pulleys
      pulley_axes: [0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0]  # unit swivel axes in frame A: each cable comes up its corner post
      inclinometer_gamma: 0.0        # rad, non-perpendicularity of the two inclinometers
      inclinometer_bias: [0.0, 0.0]  # rad, zero bias of inclinometers 1, 2 (reading = scale alpha + bias)
      inclinometer_scale: [1.0, 1.0] # scale factor of inclinometers 1, 2 (1.0 = no scale error)
      tracker_reflector: [0.0, 0.0, 0.0]  # m, the laser tracker's reflector in frame B
      tracker_frame: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # frame A in the tracker's frame (the solver's start): x y z m, quaternion x y z w
      mocap_body: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # the motion-capture body in frame B: x y z m, quaternion x y z w
      mocap_frame: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # frame A in the mocap world (the solver's start): x y z m, quaternion x y z w
    convention:                      # which points fix the 12 unidentifiable quantities (no inclinometer)
      base_origin: 1                 # a1 at the origin of A
      base_x_axis: 3                 # A's x axis toward a3 (a3.y = 0), the next corner
      platform_origin: 1             # b1 at the origin of B
      base_plane: 5                  # without inclinometers: a5 in A's xy plane (A's tilt)
      platform_x_axis: 3             # without inclinometers: B's x axis toward b3
      platform_plane: 5              # with fewer than two: b5 in B's xy plane
    workspace:                       # where poses are planned and suggested, around the home pose (robot.home_*)
      # What the 4 x 3 x 3 m frame holds (bench/workspace_extent.py; docs/model.md): all 64 corners of this box
      # are held with every tension 1 N (min_tension_margin) inside its limits, at the nominal and the simulated
      # real robot, and 99 % of the poses drawn in it. At the NOMINAL geometry only: the platform keeps 0.49 m
      # off the walls (the planes of the outer pulleys), 0.3 m off the floor, 0.9 m under the pulleys, and no
      # cable runs into the box of its attachment points (no margin: at +-0.82 m across one does by 0.3 mm, at
      # +-10.5 deg by 2 mm). That box is a proxy for the platform and the real robot's points are up to 40 mm
      # off: there cables run up to 12 mm into it at 39 of the 64 corners (8 mm at 24 in the earlier +-0.5 m box).
      # Up and down: +-0.8 m passes every check (0.2 m off the floor), +-0.9 m fails; 0.7 keeps 0.3 m off it.
      # Cables 1-7, 2-4, 3-5 and 6-8 intersect near the platform at home already (the crossing design).
      horizontal: 0.8                # m, platform centroid within +- this of home along x and y
      vertical: 0.7                  # m, ... and along z
      tilt: 0.17453292519943295      # rad (10 deg), roll and pitch within +- this
      yaw: 0.17453292519943295       # rad (10 deg), about the vertical within +- this of home_yaw
      tension_margin: 1.5            # sd, planned and suggested poses keep static tensions this far inside the limits
      min_tension_margin: 1.0        # N, ... and at least this far (the calibrated sd are millinewtons)
    topics:                          # sensor_msgs/JointState and sensor_msgs/Imu topics
      joint_states: "/joint_states"  # position = encoder cable length (m), joints robot.cable_joints
      inclinometer_1: ""               # "": no inclinometer 1
      inclinometer_1_axis: "x"       # sensitive axis in the Imu frame (x, y or z)
      inclinometer_2: ""               # "": no inclinometer 2 (either alone is one inclinometer)
      inclinometer_2_axis: "x"       # ... with axis "y"
      tracker: ""                    # "": no laser tracker (geometry_msgs/PointStamped)
      mocap: ""                      # "": no motion capture (geometry_msgs/PoseStamped of the body on the platform)
    rest:                            # dwell detection (rest poses)
      length_tolerance: 0.0001       # m, every cable within this of the dwell mean
      min_duration: 1.0              # s, shortest usable dwell after settling and trimming
      settle_time: 0.5               # s, dropped at the start of a dwell (platform swinging)
      trim_time: 0.1                 # s, dropped at the end (motion starting)
      max_gap: 0.25                  # s, a longer pause of the cable stream ends a dwell
      max_latency: 0.5               # s, a finished dwell waits this long for late tilt samples
      min_tilt_samples: 10           # fewer in a dwell: that inclinometer is silent
      max_tilt_spread: 0.0001        # rad, robust tilt spread above which the platform is not at rest
      min_tracker_samples: 10        # fewer tracker samples in a dwell: the beam was broken
      max_tracker_spread: 0.0002     # m, robust spread of the tracker over a dwell above which it is not at rest
      min_mocap_samples: 10          # fewer mocap samples in a dwell: the body was lost
      max_mocap_spread: 0.001        # m, robust spread of the mocap position over a dwell above which it is not at rest
      max_mocap_rotation_spread: 0.008726646259971648  # rad (0.5 deg), ... of the mocap rotation
      outlier_threshold: 5.0         # MADs from the dwell median beyond which a sample is dropped
    window:
      size: 100                      # most rest poses kept
      min_poses: 30                  # fewest before an identification runs
      max_age_s: 604800.0            # s (a week, stamp time), older poses leave the window
    noise:
      cable: 2.0e-05                 # m, standard deviation of one encoder sample (20 um: the reference robot's)
      tilt: 1.7453292519943296e-05   # rad (0.001 deg), of one inclinometer sample
      swivel: 0.001                  # rad, of one swivel encoder sample
      cable_resolution: 0.0          # m, encoder count (quantization step); 0.0 = none
      tracker: 1.5e-05               # m, standard deviation of one laser-tracker sample
      mocap_position: 0.0002         # m, of one motion-capture position sample
      mocap_rotation: 0.0017453292519943296  # rad (0.1 deg), of one motion-capture rotation sample
    prior:                           # manufacturing tolerance around the nominal (0.0 = none)
      base_sigma: 0.05               # m
      platform_sigma: 0.05           # m
      offset_sigma: 0.05             # m
      gamma_sigma: 0.05              # rad
      inclinometer_bias_sigma: 0.0008726646259971648  # rad (0.05 deg, a datasheet's zero offset)
      inclinometer_scale_sigma: 0.001  # scale factor (0.1 %, a datasheet's sensitivity error)
      swivel_offset_sigma: 0.1       # rad, each swivel encoder's offset around 0 (robots with swivel encoders)
      pulley_radius_sigma: 0.0005    # m, this robot's pulleys: within 0.5 mm
      tracker_reflector_sigma: 0.05  # m, prior sd of each coordinate of the reflector in B (0 = no prior)
      mocap_body_sigma: 0.05         # m, prior sd of each coordinate of the mocap body's origin in B (0 = no prior)
    identification:
      period_s: 60.0                 # s (stamp time) between identifications, when new poses came
      max_iterations: 100            # Levenberg-Marquardt iterations
      loss: "cauchy"                 # linear | huber | cauchy (cauchy: outliers barely count)
      loss_scale: 3.0                # robust threshold, in standard deviations
      max_chi2_dof: 10.0             # above: reported as a poor fit, never accepted
    state:
      file: ""                       # state file; "": $ROS_HOME/cable_calibration/<robot.name>.state.json
      params_file: ""                # ~/save writes here; "": beside the state file
      report_dir: ""                 # ~/save writes the calibration report here; "": <robot.name>.report beside the params file
    diagnostics:
      silent_after_s: 2.0            # s (wall time) without a message on a topic: reported silent
    acceptance:                      # a new estimate replaces the geometry only if ...
      auto_apply: true               # false: an accepted estimate waits as candidate.* for ~/apply or ~/reject
      holdout_fraction: 0.2          # ... on this share of the window, held out of the trial fit,
      holdout_tolerance: 2.0         # ... it scores no more than this many standard errors worse,
      min_holdout: 4                 # ... on at least this many held-out poses,
      max_holdout_excess: 10.0       # ... it explains them within this multiple of what noise and its uncertainty give,
      negligible_position: 5.0e-05   # m: held-out poses moving less than this (rms) make a worse score unfelt,
      negligible_rotation: 5.0e-05   # rad: ... and turning less than this,
      max_condition: 1000000.0       # ... conditioned below this (cables alone over pulleys: A's tilt pinned weakly, by the axes),
      max_std: 0.02                  # m, ... no length has a larger sd (the base heights: 12-15 mm at 45 rest poses),
      max_deviation: 0.15            # m, ... no coordinate or offset moved further from the nominal,
      max_gamma_deviation: 0.1       # rad, ... nor gamma,
      max_bias_deviation: 0.01       # rad, ... nor an inclinometer's zero bias,
      max_scale_deviation: 0.02      # ... nor an inclinometer's scale factor.
      max_swivel_offset_deviation: 0.5  # rad, ... nor a swivel encoder's offset.
      misfit_factor: 2.0             # residuals this many times the dwells' noise show a model error;
      misfit_gain: 0.1               # with one, a new estimate must beat the current on held-out poses by 10 %.
    change:                          # changes of the robot while it works (see docs/estimator.md)
      enabled: true                  # test each new rest pose against the current geometry
      false_alarm_poses: 10000.0     # rest poses between false alarms on a robot that does not change
      memory: 50                     # change points tested: up to this many of the latest rest poses
      min_poses: 3                   # a change must show in at least this many rest poses
      recovery_poses: 10             # after a change, identify again with this many poses of the changed robot
      track_drift: true              # follow creeping encoder offsets with a rate per cable
    lifecycle:
      autostart: true                # configure and activate at start; false: wait for a lifecycle manager
    markers:                         # ~/markers (visualization_msgs/MarkerArray, latched)
      frame_id: "cable_base"         # TF frame of the base frame A
      ellipsoid_scale: 100.0         # 3-sigma ellipsoids drawn this many times their size
