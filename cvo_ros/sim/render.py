"""MuJoCo offscreen rendering: colour and metric z-depth of one camera pose in one pass.

The camera is a free camera placed at the agent's eye (``CAMERA_HEIGHT`` above base_link),
level, looking along base x; a ``tilt`` (a hand-held camera's height, roll and pitch) turns
the camera MuJoCo made from it before drawing. One ``mjr_render`` fills the offscreen buffer; one
``mjr_readPixels`` reads colour and depth from it. Depth is read with ``mjDEPTH_ZEROFAR``
(reversed z, better precision far away) and linearised with the near and far planes.
OpenGL rows come bottom-up and are flipped.

Geoms wholly outside the camera's view are culled before each frame (moved to a geom group
the scene option hides). MuJoCo draws every geom it is given, and in software rendering
(llvmpipe) each costs about 25 us whatever its size on screen: an apartment of 228 boxes, three
quarters of them out of any one view, took 12.7 ms a frame, and takes 7.7 ms culled. A geom
that is culled would have drawn no pixel, so the images are the same.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..errors import SimError
from ..types import Intrinsics

CAMERA_HEIGHT = 0.88
HFOV_DEG = 70.0
CAMERA_FRAME = "camera_optical"
# The geom group that culled geoms go to: one MuJoCo's default scene option already hides.
_CULLED_GROUP = 5
# Slack on the view's half-angles, so that rounding never culls a geom at the image's edge.
_CULL_SLACK = 1.02


def camera_intrinsics(width: int, height: int, *, hfov_deg: float = HFOV_DEG, frame_id: str = CAMERA_FRAME) -> Intrinsics:
    """The pinhole model of the rendered images, with pixel centres at integer coordinates.

    OpenGL puts the optical axis at the centre of the image rectangle, which is pixel
    ((w - 1) / 2, (h - 1) / 2) in the ROS / OpenCV convention.
    """
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return Intrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0, frame_id)


def _compile_with_images(mujoco, xml: str, images: dict):
    """Compile ``xml`` with each texture's ``file`` replaced by its image from ``images``
    (file name -> ``uint8 (H, W, 3)``): the same model as loading PNGs, without encoding and
    decoding them."""
    spec = mujoco.MjSpec.from_string(xml)
    for tex in spec.textures:
        image = images.get(tex.file)
        if image is None:
            continue
        tex.file = ""
        tex.height, tex.width = int(image.shape[0]), int(image.shape[1])
        tex.nchannel = 3
        tex.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
    return spec.compile()


def _geom_corners(mujoco, model, data) -> tuple[np.ndarray, np.ndarray]:
    """Each geom's bounding box corners in the world, ``(ngeom, 8, 3)``, and which geoms are
    never culled (planes: unbounded)."""
    local = model.geom_aabb.reshape(-1, 2, 3)  # centre, half-size in the geom's frame
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
    corners = local[:, None, 0, :] + signs[None] * local[:, None, 1, :]
    rot = data.geom_xmat.reshape(-1, 3, 3)
    world = np.einsum("gij,gkj->gki", rot, corners) + data.geom_xpos[:, None, :]
    return world, model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE


def gl_context(width: int, height: int):
    """A new offscreen OpenGL context (``mujoco.GLContext``) for ``width`` x ``height`` images;
    the caller frees it (``.free()``)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco

        return mujoco.GLContext(int(width), int(height))
    except Exception as err:  # an unknown MUJOCO_GL, no driver: mujoco raises bare RuntimeError / FatalError types
        raise SimError(f"no OpenGL context for MUJOCO_GL={os.environ['MUJOCO_GL']}: {err}") from err


class GLContexts:
    """OpenGL contexts by image size, each made on first use and freed together (``close``,
    or ``with``): what a process that renders apartment after apartment keeps."""

    def __init__(self):
        self._by_size: dict[tuple[int, int], object] = {}

    def get(self, width: int, height: int):
        key = (int(width), int(height))
        if key not in self._by_size:
            self._by_size[key] = gl_context(*key)
        return self._by_size[key]

    def close(self) -> None:
        for gl in self._by_size.values():
            gl.free()
        self._by_size.clear()

    def __enter__(self) -> GLContexts:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def camera_axes(yaw: float, roll: float = 0.0, pitch: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's forward, left and up axes in map: level along ``yaw``, then pitched up by
    ``pitch`` (about its left axis, nose up positive) and rolled by ``roll`` (about its forward
    axis, right-handed: positive turns the image's top to the right)."""
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, left, up = np.array([c, s, 0.0]), np.array([-s, c, 0.0]), np.array([0.0, 0.0, 1.0])
    if pitch:
        fwd, up = fwd * math.cos(pitch) + up * math.sin(pitch), up * math.cos(pitch) - fwd * math.sin(pitch)
    if roll:
        up, left = up * math.cos(roll) + np.cross(fwd, up) * math.sin(roll), \
            left * math.cos(roll) + np.cross(fwd, left) * math.sin(roll)
    return fwd, left, up


class Renderer:
    """An offscreen renderer of one MJCF scene at ``width`` x ``height``. The texture files the
    scene names come from ``assets`` (name -> PNG bytes) when given, else from the images the
    scene carries (``scenes.MjcfScene``).

    ``cull`` (default on) skips geoms wholly out of view; it assumes the scene's geoms never
    move, as in the generated apartments (the camera is not a body). ``gl``: an OpenGL context
    (``gl_context``) to render in, which the caller keeps and frees; by default the renderer
    makes its own. One context serves renderer after renderer: llvmpipe compiles its texture
    shaders once per context, about 0.2 s of every new scene's set-up.

    ``close()`` it (or use ``with``): that frees its scene and, unless it was given one, its
    OpenGL context.
    """

    def __init__(self, mjcf: str, *, width: int, height: int, assets: dict[str, bytes] | None = None,
                 cull: bool = True, gl=None):
        # The backend must be chosen before mujoco is imported; the caller may override it.
        os.environ.setdefault("MUJOCO_GL", "egl")
        try:
            import mujoco
        except (ImportError, RuntimeError) as err:  # RuntimeError: an unknown MUJOCO_GL
            raise SimError(f"mujoco cannot be imported (MUJOCO_GL={os.environ['MUJOCO_GL']}): {err}") from err
        self._mj = mujoco
        self.width, self.height = int(width), int(height)
        try:
            images = getattr(mjcf, "images", None)
            if assets is None and images:
                self.model = _compile_with_images(mujoco, str(mjcf), images)
            else:
                self.model = mujoco.MjModel.from_xml_string(str(mjcf), assets or {})
        except ValueError as err:
            raise SimError(f"invalid scene: {err}") from err
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self._owns_gl = gl is None
        self._gl = gl_context(self.width, self.height) if gl is None else gl
        self._gl.make_current()
        self._scene = mujoco.MjvScene(self.model, maxgeom=self.model.ngeom + 10)
        self._ctx = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._cam.elevation = 0.0
        self._cam.distance = 1e-3
        self.cull = bool(cull)
        self._opt.geomgroup[_CULLED_GROUP] = 0
        self._groups = self.model.geom_group.copy()
        self._corners, self._always = _geom_corners(mujoco, self.model, self.data)
        fovy = math.radians(float(self.model.vis.global_.fovy))
        self._tan_y = math.tan(fovy / 2.0) * _CULL_SLACK
        self._tan_x = math.tan(fovy / 2.0) * self.width / self.height * _CULL_SLACK
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._depth = np.empty((self.height, self.width), dtype=np.float32)
        extent = self.model.stat.extent
        n, f = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
        self.near, self.far = float(n), float(f)
        c = -(f + n) / (f - n)
        d = -2.0 * f * n / (f - n)
        self._c2, self._d2 = -(c + 1.0) / 2.0, -d / 2.0

    def render(self, pose, tilt=None) -> tuple[np.ndarray, np.ndarray]:
        """Render base_link pose ``(x, y, yaw)`` in map; ``tilt`` ``(dz, roll, pitch)`` (metres,
        radians; see ``camera_axes``) moves the camera off its level mount, about its own centre.

        Returns ``rgb uint8 (H, W, 3)`` and ``depth float32 (H, W)``, metres along the optical
        axis, NaN where nothing was hit.
        """
        mj = self._mj
        # Another renderer may have made its own context current since (7 us when it is ours).
        self._gl.make_current()
        x, y, yaw = (float(v) for v in pose)
        dz, roll, pitch = (0.0, 0.0, 0.0) if tilt is None else (float(v) for v in tilt)
        fwd, left, up = camera_axes(yaw, roll, pitch)
        eye = np.array([x, y, CAMERA_HEIGHT + dz])
        # The free camera sits `distance` behind its lookat point: put the eye exactly on the pose.
        self._cam.lookat[:] = np.array([x, y, CAMERA_HEIGHT]) + camera_axes(yaw)[0] * self._cam.distance
        self._cam.azimuth = math.degrees(yaw)
        if self.cull:
            self.model.geom_group[:] = np.where(self._in_view(eye, fwd, left, up), self._groups, _CULLED_GROUP)
        mj.mjv_updateScene(self.model, self.data, self._opt, None, self._cam, mj.mjtCatBit.mjCAT_ALL, self._scene)
        if tilt is not None:
            # A free camera cannot roll: turn the OpenGL cameras MuJoCo made from it instead (the
            # same frustum; the headlight, ambient only, does not care where it points). Level
            # frames keep MuJoCo's own camera, and so every data set renders as it always did.
            for gl_cam in self._scene.camera:
                gl_cam.pos[:], gl_cam.forward[:], gl_cam.up[:] = eye, fwd, up
        mj.mjr_render(self._viewport, self._scene, self._ctx)
        mj.mjr_readPixels(self._rgb, self._depth, self._viewport, self._ctx)
        rgb = self._rgb[::-1].copy()
        z = self._depth[::-1]
        with np.errstate(divide="ignore"):
            depth = (self._d2 / (z + self._c2)).astype(np.float32)
        depth[z <= 0.0] = np.nan  # zero-far: nothing hit
        return rgb, depth

    @property
    def geoms_drawn(self) -> int:
        """How many geoms the last frame drew."""
        return int(self._scene.ngeom)

    def _in_view(self, eye: np.ndarray, fwd: np.ndarray, left: np.ndarray, up: np.ndarray) -> np.ndarray:
        """Which geoms may show from a camera at ``eye`` with axes ``fwd``, ``left``, ``up``: all
        but those with every corner beyond one side of the view (or behind the near plane)."""
        d = self._corners - eye
        z = d @ fwd   # along the view
        x = d @ left  # to the left
        y = d @ up
        out = ((z < self.near).all(-1) | (x > z * self._tan_x).all(-1) | (-x > z * self._tan_x).all(-1)
               | (y > z * self._tan_y).all(-1) | (-y > z * self._tan_y).all(-1))
        return ~out | self._always

    def close(self) -> None:
        if getattr(self, "_gl", None) is not None:
            self._gl.make_current()  # free our textures and buffers, not another renderer's
            self._ctx.free()
            if self._owns_gl:
                self._gl.free()
            self._gl = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing left to free
            pass
