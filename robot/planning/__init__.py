"""Where the arm goes: grasp poses, the views it takes of a fruit, and joint paths where a
straight joint move is not free (:mod:`robot.planning.joint_planner`)."""
