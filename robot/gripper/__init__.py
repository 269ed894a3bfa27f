"""The Franka Hand: its contract (:mod:`robot.gripper.base`) and its driver on franky-control
(:mod:`robot.gripper.franky`)."""
