"""Offscreen rendering of the rig's cameras with MuJoCo (EGL; on the CPU through Mesa).

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is imported, so the backend is
chosen before that, by :func:`robot.sim.gl.choose_gl_backend` (the rig calls it before it
starts the camera process).

One OpenGL context renders every camera; colour and depth come from the same pass
(``mjr_readPixels`` reads both buffers), and segmentation is a second pass only when labels
are asked for. The renderer owns its own ``MjData``: the physics thread hands it joint
positions (a snapshot), so rendering never reads the state while it is being stepped.
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np

from localisation.types import Intrinsics

log = logging.getLogger(__name__)


class SceneRenderer:
    """Renders RGB, metric depth and geom-id images of named cameras.

    Must be created and used in one thread (it owns an OpenGL context).
    """

    def __init__(self, model: mujoco.MjModel, intrinsics: dict[str, Intrinsics]):
        self.model = model
        self.data = mujoco.MjData(model)
        self.intrinsics = intrinsics
        width = max(k.width for k in intrinsics.values())
        height = max(k.height for k in intrinsics.values())
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=20000)
        self._option = mujoco.MjvOption()
        self._cams: dict[str, mujoco.MjvCamera] = {}
        for name in intrinsics:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cam.fixedcamid < 0:
                raise ValueError(f"camera {name!r} is not in the scene")
            self._cams[name] = cam
        extent = model.stat.extent
        self._near = model.vis.map.znear * extent
        self._far = model.vis.map.zfar * extent

    def set_state(self, qpos: np.ndarray) -> None:
        """Pose the scene: joint positions from a physics snapshot."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def render(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """Colour ``uint8 (H, W, 3)`` and depth ``float32 (H, W)`` metres along the optical axis
        (0 where nothing was hit) from ``camera`` at the current state."""
        k = self.intrinsics[camera]
        viewport = self._draw(camera, segmentation=False)
        rgb = np.empty((k.height, k.width, 3), np.uint8)
        zbuf = np.empty((k.height, k.width), np.float32)
        mujoco.mjr_readPixels(rgb, zbuf, viewport, self._ctx)
        return np.ascontiguousarray(rgb[::-1]), self._linear_depth(zbuf[::-1])

    def render_geom_ids(self, camera: str) -> np.ndarray:
        """``int32 (H, W)``: the model geom id seen at each pixel, −1 for none."""
        k = self.intrinsics[camera]
        viewport = self._draw(camera, segmentation=True)
        rgb = np.empty((k.height, k.width, 3), np.uint8)
        mujoco.mjr_readPixels(rgb, None, viewport, self._ctx)
        rgb = rgb[::-1].astype(np.int32)
        seg = rgb[..., 0] + (rgb[..., 1] << 8) + (rgb[..., 2] << 16) - 1  # scene-geom index
        geom_of_scene = np.full(self._scene.ngeom + 1, -1, np.int32)
        for i in range(self._scene.ngeom):
            sg = self._scene.geoms[i]
            if sg.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                geom_of_scene[i] = sg.objid
        seg = np.where((seg >= 0) & (seg < self._scene.ngeom), seg, self._scene.ngeom)
        return geom_of_scene[seg]

    def camera_pose(self, camera: str) -> np.ndarray:
        """``T_base_cam`` (OpenCV axes) of ``camera`` at the current state — the truth."""
        cid = self._cams[camera].fixedcamid
        T = np.eye(4)
        T[:3, :3] = self.data.cam_xmat[cid].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = self.data.cam_xpos[cid]
        return T

    def close(self) -> None:
        self._ctx.free()
        self._gl.free()

    def _draw(self, camera: str, *, segmentation: bool) -> mujoco.MjrRect:
        k = self.intrinsics[camera]
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segmentation
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segmentation
        mujoco.mjv_updateScene(
            self.model,
            self.data,
            self._option,
            None,
            self._cams[camera],
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        viewport = mujoco.MjrRect(0, 0, k.width, k.height)
        mujoco.mjr_render(viewport, self._scene, self._ctx)
        return viewport

    def _linear_depth(self, zbuf: np.ndarray) -> np.ndarray:
        near, far = self._near, self._far
        depth = near / (1.0 - zbuf * (1.0 - near / far))
        depth[zbuf >= 1.0 - 1e-7] = 0.0  # background: no return
        return depth.astype(np.float32)
