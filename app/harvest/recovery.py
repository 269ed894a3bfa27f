"""What an attempt does after it failed: recover from a reflex, reconnect a lost arm, back
off from the tree; and opening the hand, which the approach does too. The base of
:class:`app.harvest.phases.AttemptPhases`, apart so that each module stays short."""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from app.harvest.config import OPEN_WIDTH, HarvestConfig
from app.harvest.states import State
from robot.arm.base import ArmError
from robot.cell import Cell
from robot.gripper.base import GripperError
from robot.planning.grasp import GraspPlan
from robot.safety.guarded import GuardedArm
from robot.safety.limits import LimitError

log = logging.getLogger(__name__)


class Recovery:
    """The recovery phases; the attributes are :class:`~app.harvest.phases.AttemptPhases`'s."""

    cell: Cell
    arm: GuardedArm
    config: HarvestConfig
    step: Callable[[State], None]

    def open_hand(self) -> None:
        """Open the hand unless it is open wide enough; it holds nothing from now on."""
        if self.cell.gripper.width() < OPEN_WIDTH:
            self.cell.gripper.open()
        self.arm.checker.hold(None)

    def recover_reflex(self, plan: GraspPlan | None) -> None:
        """After a reflex: the arm's automatic recovery, then back off (or, when that fails,
        wait for the operator)."""
        self.step(State.FAULT)
        if not self.cell.arm.recover():
            log.error("automatic error recovery failed; the operator must recover the arm")
            return
        self.back_off(plan)

    def reconnect(self) -> None:
        """The connection to the robot dropped (libfranka's 1 kHz link timed out): connect
        again, so that the job goes on with the next fruit."""
        self.step(State.FAULT)
        try:
            for part in (self.cell.arm, self.cell.gripper):
                part.disconnect()
                part.connect()
        except Exception as e:
            log.error("could not reconnect to the arm: %s", e)
            raise

    def back_off(self, plan: GraspPlan | None) -> None:
        """After a failed attempt near the tree: open the hand, pull straight back out."""
        try:
            self.open_hand()
            T = self.arm.state().T_base_tcp
            if plan is not None and np.linalg.norm(T[:3, 3] - plan.G) < 0.2:
                back = T.copy()
                back[:3, 3] -= 0.12 * plan.axis
                self.arm.move_linear(back, dynamics_factor=self.config.approach_factor)
        except (LimitError, ArmError, GripperError) as e:
            log.warning("backing off after a failed attempt: %s", e)
