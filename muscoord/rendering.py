"""Offscreen frames of the bodies: the one renderer behind `LeggedEnv.render`, the
Gymnasium env's `render()` and the analysis filmstrip and video.

MuJoCo renders offscreen through the GL backend that `MUJOCO_GL` names, read when
`mujoco` is first imported (so set it before Python starts): `egl` (system package
libegl1; Mesa's software EGL renders without a GPU) or `osmesa` (libosmesa6).
`check_renderer()` raises `RendererUnavailable`, a one-line `ConfigError`, when neither
works; `renderer_problem()` returns that line instead ("" when rendering works).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from muscoord.config import ConfigError

CAMERA = "track"  # the body's side camera that follows its centre of mass (bodies/*.xml)
HEIGHT, WIDTH = 240, 320  # default frame size, pixels

HOW = "set MUJOCO_GL=egl (system package libegl1) or MUJOCO_GL=osmesa (libosmesa6) before starting Python"
_problem: str | None = None  # renderer_problem()'s answer, probed once per process


class RendererUnavailable(ConfigError):
    """No offscreen GL backend: the message says which MUJOCO_GL to set and what to install."""


def renderer_problem() -> str:
    """"" when MuJoCo can render offscreen in this process, else why not (one line)."""
    global _problem
    if _problem is None:
        _problem = _probe()
    return _problem


def check_renderer() -> None:
    """Raise RendererUnavailable (one line) unless MuJoCo can render offscreen here."""
    problem = renderer_problem()
    if problem:
        raise RendererUnavailable(problem)


def _probe() -> str:
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if backend not in ("egl", "osmesa", "glfw", "glx"):
        why = "MUJOCO_GL is not set" if not backend else f"MUJOCO_GL={backend} is not an offscreen backend"
        return f"cannot render: {why}; {HOW}"
    try:
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        with mujoco.Renderer(model, 8, 8) as renderer:
            renderer.update_scene(mujoco.MjData(model))
            renderer.render()
    except Exception as err:  # the GL backends raise many kinds of errors
        cause = str(err).splitlines()[0] if str(err) else type(err).__name__
        return f"cannot render with MUJOCO_GL={backend} ({type(err).__name__}: {cause[:160]}); {HOW}"
    return ""


class FrameRenderer:
    """RGB frames of poses of one body, from its tracking camera.

    Made from any model of the body (all envs of a `LeggedEnv` share its structure);
    `frame(model, qpos)` draws the pose qpos [nq] on `model`'s own terrain, which it
    uploads each call (envs differ in terrain, and a reset draws a new one).
    """

    def __init__(self, model: mujoco.MjModel, height: int = HEIGHT, width: int = WIDTH):
        check_renderer()
        for name, value in (("height", height), ("width", width)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"render {name} must be an integer >= 1 (pixels), got {value!r}")
        limit = (int(model.vis.global_.offheight), int(model.vis.global_.offwidth))
        if height > limit[0] or width > limit[1]:
            raise ConfigError(f"render size {height}x{width} exceeds the model's offscreen buffer "
                              f"{limit[0]}x{limit[1]} (height x width)")
        self.height, self.width = int(height), int(width)
        self._renderer = mujoco.Renderer(model, self.height, self.width)
        self._data = mujoco.MjData(model)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
        self._option = mujoco.MjvOption()

    def frame(self, model: mujoco.MjModel, qpos: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The frame uint8 [H, W, 3] of pose qpos [nq] on `model` (into `out` if given)."""
        renderer, data = self._renderer, self._data
        if model.nhfield:  # the terrain of this env and episode; Renderer has no public upload
            renderer._gl_context.make_current()
            for h in range(model.nhfield):
                mujoco.mjr_uploadHField(model, renderer._mjr_context, h)
        data.qpos[:] = qpos
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mujoco.mjv_updateScene(model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, renderer.scene)
        return renderer.render(out=out)

    def close(self) -> None:
        self._renderer.close()
