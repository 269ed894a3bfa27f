"""The rig: FR3 kinematics, arm, gripper, cameras, calibration and the simulated cell.

Imports ``localisation`` only for its types.
"""
