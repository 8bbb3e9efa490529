"""Offscreen rendering of task and tool images with MuJoCo's own renderer (headless GL).

One GL context per process is shared by every model it renders: creating a context costs
about 150 ms, an ``MjrContext`` for a new model about 7 ms and a 128 x 128 image about 0.6 ms
(measured on the 2-core CPU machine with Mesa EGL). Shadows and reflections are off.
"""

from __future__ import annotations

import sys

import numpy as np
import trimesh

from models.cameras import IMAGE_SIZE, TASK_VIEW_CENTER, TASK_VIEW_EXTENT
from sim.errors import RenderError

_GL_CONTEXT = None
#: the context's own surface [px]. Images render into each model's offscreen framebuffer
#: (``offwidth`` x ``offheight``), which this does not bound: a 1,024 px render through it is the
#: same, pixel for pixel, as through a 1,024 px context (Mesa EGL). So the one context is never
#: replaced, which would free the ``MjrContext`` of every live renderer with it.
_GL_SURFACE = 512


def _gl_context():
    """The process's GL context, created on first use and made current."""
    global _GL_CONTEXT
    import mujoco

    if _GL_CONTEXT is None:
        from sim import gl

        error = None
        hook, sys.unraisablehook = sys.unraisablehook, lambda _: None  # a half-made GLContext fails in __del__ too
        try:
            try:
                ctx = mujoco.GLContext(_GL_SURFACE, _GL_SURFACE)
                ctx.make_current()
            except Exception as exc:  # noqa: BLE001 - mujoco raises several types depending on the backend
                error = gl.context_error(exc)
        finally:  # the half-made context is freed with the exception, before this
            sys.unraisablehook = hook
        if error is not None:
            raise error
        _GL_CONTEXT = ctx
    _GL_CONTEXT.make_current()
    return _GL_CONTEXT


class ModelRenderer:
    """Renders RGB images and per-geom masks of one compiled MuJoCo model from its cameras."""

    def __init__(self, model, size: int = IMAGE_SIZE) -> None:
        import mujoco

        _gl_context()
        self.model = model
        self.data = mujoco.MjData(model)
        self.size = size
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, model.ngeom + 10))
        self._option = mujoco.MjvOption()
        try:
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except mujoco.FatalError as exc:  # a context that started without a working GL (glfw, no display)
            from sim import gl

            raise gl.context_error(exc) from exc
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._rect = mujoco.MjrRect(0, 0, size, size)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        mujoco.mj_forward(model, self.data)

    def forward(self) -> None:
        import mujoco

        mujoco.mj_forward(self.model, self.data)

    def _render(self, camera: int | str, segment: bool) -> np.ndarray:
        import mujoco

        cam_id = (camera if isinstance(camera, int)
                  else mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera))
        if not 0 <= cam_id < self.model.ncam:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise RenderError(f"unknown camera {camera!r}; this model has {names}")
        self._camera.fixedcamid = cam_id
        mujoco.mjv_updateScene(self.model, self.data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        _gl_context()
        # Every MjrContext has its own offscreen framebuffer: bind ours, another renderer may have
        # bound (or freed) its own since our last frame.
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        buf = np.empty((self.size, self.size, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(buf, None, self._rect, self._ctx)
        return np.flipud(buf)

    def rgb(self, camera: int | str) -> np.ndarray:
        """(size, size, 3) uint8 image."""
        return self._render(camera, segment=False)

    def geom_mask(self, camera: int | str, geom_ids: list[int]) -> np.ndarray:
        """(size, size) bool: pixels where one of ``geom_ids`` is the nearest surface."""
        import mujoco

        img = self._render(camera, segment=True).astype(np.int64)
        segid = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16) - 1  # 0 is background
        wanted = np.zeros(self._scene.ngeom + 1, dtype=bool)
        for i in range(self._scene.ngeom):
            g = self._scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in geom_ids and g.segid >= 0:
                wanted[g.segid] = True
        valid = (segid >= 0) & (segid < len(wanted))
        out = np.zeros(segid.shape, dtype=bool)
        out[valid] = wanted[segid[valid]]
        return out

    def close(self) -> None:
        if self._ctx is not None:
            _gl_context()
            self._ctx.free()
            self._ctx = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001, S110 -- at interpreter exit the GL context may be gone already
            pass


def compile_mjcf(root) -> object:
    """Compiles a ``dm_control.mjcf`` model (with its assets) to an ``mujoco.MjModel``."""
    import mujoco

    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def render_tool_views(mesh: trimesh.Trimesh, texture: int, size: int = IMAGE_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """The 12 tool views and the top-down view of a tool mesh (tool frame, metres).

    Returns:
      rgb: (13, size, size, 3) uint8, views 0..11 then top-down.
      silhouette: (13, size, size) bool.
    """
    import mujoco

    from models.tool_scene import TOOL_GEOM, tool_view_model

    renderer = ModelRenderer(compile_mjcf(tool_view_model(mesh, texture, size)), size)
    try:
        gid = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, TOOL_GEOM)
        n = renderer.model.ncam
        rgb = np.stack([renderer.rgb(c) for c in range(n)])
        sil = np.stack([renderer.geom_mask(c, [gid]) for c in range(n)])
    finally:
        renderer.close()
    return rgb, sil


#: Obstacle geoms pooled in the task renderer's model; unused ones are parked under the table.
MAX_OBSTACLES = 8


class TaskRenderer:
    """Renders top-down task images from one pre-compiled model, moving its pooled geoms.

    Re-using the model avoids a compile and an ``MjrContext`` per task (about 1 ms per image).
    """

    def __init__(self, size: int = IMAGE_SIZE) -> None:
        import mujoco

        from models.world import task_model
        from sim.specs import Box, TaskSpec

        template = TaskSpec("A", (0.0, 0.3), tuple(Box(0.0, -5.0, 0.01, 0.01) for _ in range(MAX_OBSTACLES)))
        self._r = ModelRenderer(compile_mjcf(task_model(template, size)), size)
        m = self._r.model
        self._obstacles = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{i}") for i in range(MAX_OBSTACLES)]
        self._button = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "button")
        self._cap = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "button_cap")
        self._front = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "boundary_front")
        self._sides = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"boundary_{s}") for s in ("left", "right")]
        self._front_y = float(m.geom_pos[self._front][1])
        self._side_y = [float(m.geom_pos[g][1]) for g in self._sides]

    def render(self, task) -> np.ndarray:
        """(size, size, 3) uint8 top-down image of ``task`` (a ``TaskSpec``)."""
        if len(task.obstacles) > MAX_OBSTACLES:
            raise RenderError(f"a task may have at most {MAX_OBSTACLES} obstacles, got {len(task.obstacles)}")
        lo, hi = TASK_VIEW_CENTER[1] - TASK_VIEW_EXTENT / 2, TASK_VIEW_CENTER[1] + TASK_VIEW_EXTENT / 2
        if not lo < task.boundary_y < task.target[1] + task.target_radius < hi:
            raise RenderError(f"the task camera sees y in ({lo:g}, {hi:g}) m: the task's front boundary y_b = "
                              f"{task.boundary_y:g} and its button's far edge y = "
                              f"{task.target[1] + task.target_radius:g} must lie within it")
        m = self._r.model
        for i, gid in enumerate(self._obstacles):
            if i < len(task.obstacles):
                b = task.obstacles[i]
                m.geom_size[gid] = (b.hx, b.hy, b.height / 2)
                m.geom_pos[gid] = (b.cx, b.cy, b.height / 2)
            else:
                m.geom_pos[gid] = (0.0, -5.0, -1.0)
        m.body_pos[self._button] = (task.target[0], task.target[1], 0.0)
        m.geom_size[self._cap][0] = task.target_radius
        shift = task.boundary_y  # the template was built with y_b = 0
        m.geom_pos[self._front][1] = self._front_y + shift
        for g, y in zip(self._sides, self._side_y):
            m.geom_pos[g][1] = y + shift
        self._r.forward()
        return self._r.rgb("task_top")

    def close(self) -> None:
        self._r.close()


def render_topdown_silhouette(mesh: trimesh.Trimesh, size: int = IMAGE_SIZE) -> np.ndarray:
    """(size, size) bool top-down silhouette of a mesh in the tool frame (``tool_top`` camera)."""
    import mujoco

    from models.tool_scene import TOOL_GEOM, tool_view_model

    renderer = ModelRenderer(compile_mjcf(tool_view_model(mesh, 0, size)), size)
    try:
        gid = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, TOOL_GEOM)
        return renderer.geom_mask("tool_top", [gid])
    finally:
        renderer.close()


class MeshViews:
    """Silhouettes of many meshes that share one face list (decoded meshes of one template).

    The tool-view model is compiled once around ``mesh``; each call writes new vertices into it
    and re-uploads that one mesh, instead of compiling a model and an ``MjrContext`` per
    mesh (about 11 ms instead of 55 ms per 512 x 512 silhouette on the 2-core CPU machine, pixel
    for pixel the same image). MuJoCo's compiler recentres a mesh on its centre of mass and turns
    it to its principal axes, moving the geom to compensate; the written vertices are in the tool
    frame, so the geom is put back at the origin, unrotated.
    """

    def __init__(self, mesh: trimesh.Trimesh, size: int = IMAGE_SIZE) -> None:
        import mujoco

        from models.tool_scene import TOOL_GEOM, tool_view_model

        self.faces = np.asarray(mesh.faces)
        self._r = ModelRenderer(compile_mjcf(tool_view_model(mesh, 0, size)), size)
        m = self._r.model
        self._geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, TOOL_GEOM)
        self._mesh = int(m.geom_dataid[self._geom])
        self._adr, nv = int(m.mesh_vertadr[self._mesh]), int(m.mesh_vertnum[self._mesh])
        f0, nf = int(m.mesh_faceadr[self._mesh]), int(m.mesh_facenum[self._mesh])
        if nv != len(mesh.vertices) or not np.array_equal(m.mesh_face[f0:f0 + nf], self.faces):
            self._r.close()  # the compiler merged repeated vertices or dropped faces: no fixed topology
            raise RenderError(f"MuJoCo changed the mesh on compiling ({len(mesh.vertices)} -> {nv} vertices, "
                              f"{len(self.faces)} -> {nf} faces); render it with render_topdown_silhouette")
        self._nv = nv

    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        """(size, size) bool top-down silhouette of the mesh with these (V, 3) vertices [m] (tool frame)."""
        import mujoco

        v = np.asarray(vertices, dtype=float)
        if v.shape != (self._nv, 3) or not np.isfinite(v).all():
            raise RenderError(f"expected ({self._nv}, 3) finite vertices, got shape {v.shape}")
        m = self._r.model
        m.mesh_vert[self._adr:self._adr + self._nv] = v
        m.geom_pos[self._geom] = 0.0
        m.geom_quat[self._geom] = (1.0, 0.0, 0.0, 0.0)
        _gl_context()
        mujoco.mjr_uploadMesh(m, self._r._ctx, self._mesh)
        self._r.forward()
        return self._r.geom_mask("tool_top", [self._geom])

    def close(self) -> None:
        self._r.close()
