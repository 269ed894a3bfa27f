"""The FR3 arm: its contract (:mod:`robot.arm.base`) and its driver on franky-control
(:mod:`robot.arm.franky`)."""
