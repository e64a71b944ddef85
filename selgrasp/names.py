"""Names the command line offers before it imports anything heavy (its ``--help`` loads no JAX, Warp, trimesh
or MuJoCo): the built-in grippers (``robot.grippers``) and the paper's six printed objects (``sim.objects``)."""

GRIPPER_NAMES = ("robotiq_2f140", "robotiq_2f85", "franka_panda")
OBJECT_NAMES = ("bar_clamp", "gearbox", "nozzle", "part1", "part3", "vase")
