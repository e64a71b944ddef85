gripper: robotiq_2f140
seed: 0
perception:
  min_depth: 0.15
  max_depth: 1.5
  max_object_points: 2048
  nb_neighbors: 20
  std_ratio: 2.0
  voxel_size: 0.005
generator:
  num_candidates: 2000
  friction: 0.5
  width_clearance: 0.02
  min_width: 0.004
  normal_neighbours: 20
  max_approach_spread: 1.0471975511965976
  depth_range:
  - -0.03
  - 0.01
filters:
  min_score: 0.8
  max_approach_angle: 1.0471975511965976
  max_rotation_angle: 3.141592653589793
collision:
  margin: 0.0
  backend: auto
  plane:
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  plane_frame: base
robot:
  T_flange_gripper: null
  T_gripper_camera: null
  home:
  - 0.0
  - -1.5707963267948966
  - 1.5707963267948966
  - -1.5707963267948966
  - -1.5707963267948966
  - 0.0
  max_velocity: 3.141592653589793
  max_acceleration: 3.141592653589793
  pregrasp_distance: 0.08
  lift_height: 0.15
  rate_hz: 125.0
