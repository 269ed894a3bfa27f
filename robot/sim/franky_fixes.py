"""Two fixes to franky-sim 1.0.4 that a trustworthy rig needs (both found in our tests).

- Joint 7's PD damping (kv = 200 N·m·s/rad on about 0.078 kg·m² with armature) is unstable at
  the explicit 1 ms step (kv·dt/I ≈ 2.6 > 2): after any motion joint 7 chatters at ±0.08 rad/s
  1.8 mrad off target and never settles. :data:`STABLE_KV` halves it.
- The gripper server's ``stop()`` drops the move or grasp it interrupts without an answer, after
  which libfranka's gripper never completes another command. :func:`patch_gripper_stop` makes
  it answer "aborted", as a real Franka Hand does.
"""

from __future__ import annotations

from franky_sim.mujoco_simulator import MUJOCO_DEFAULT_KV

STABLE_KV = (*tuple(MUJOCO_DEFAULT_KV[:6]), 100.0)

_patched = False


def patch_gripper_stop() -> None:
    """Make franky-sim's gripper answer the command that ``stop()`` cuts short (idempotent)."""
    global _patched
    if _patched:
        return
    from franky_sim.franka_gripper_protocol import GripperCommandStatus
    from franky_sim.franka_gripper_server import BaseCommand, FrankaGripperServer

    original = FrankaGripperServer.stop

    def stop(self, command_id, tcp_socket):
        if self._pending_command_id is not None and self._pending_tcp_socket is not None:
            BaseCommand.send_response(
                self._pending_tcp_socket,
                self._pending_command_type,
                self._pending_command_id,
                GripperCommandStatus.kAborted,
                command_type_struct="H",
                status_type_struct="H",
            )
        original(self, command_id, tcp_socket)

    FrankaGripperServer.stop = stop
    _patched = True
