"""Offscreen rasterisation with pyrender (EGL): the only module that imports pyrender.

Renders triangle meshes given in world (ENU) metres from a rangebench ``CameraModel`` +
``CameraPose``, into a viewport of the full image by shifting the principal point, so a
small crop around a character costs a small render and matches the same pixels of a
full-frame render.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass

import numpy as np

from rangebench.types import CameraModel, CameraPose


def _preload_triton() -> None:
    # triton's bundled LLVM segfaults when it is loaded after Mesa's llvmpipe (the EGL
    # context below), and torch imports triton lazily (torch._dynamo, pulled in by
    # torchvision.ops and ultralytics). Loaded first, both coexist (checked: render, then
    # torchvision.ops and torch._dynamo import fine), so it is loaded before any context.
    from importlib.util import find_spec

    if "triton" not in sys.modules and find_spec("triton") is not None:
        import triton  # noqa: F401


def _pyrender():
    """pyrender, imported with an offscreen GL platform and triton loaded ahead of GL."""
    if "pyrender" not in sys.modules:
        from rangebench.env import use_offscreen_gl

        use_offscreen_gl()
        _preload_triton()
    import pyrender

    return pyrender

# OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z back).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class MeshItem:
    """A mesh to draw. ``vertices_m`` (n, 3) world metres, ``faces`` (m, 3) int,
    ``vertex_colors`` (n, 3|4) uint8 or None (then ``color_rgba``); ``uv`` (n, 2) with
    ``texture`` (H, W, 3|4) uint8 for a textured mesh; ``smooth`` for vertex normals."""

    vertices_m: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray | None = None
    color_rgba: tuple[int, int, int, int] = (180, 180, 180, 255)
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    smooth: bool = True
    metallic: float = 0.0
    roughness: float = 0.9
    cast_shadows: bool = True


@dataclass(frozen=True)
class Light:
    """Sun (directional) light: ``direction_world`` points from the sun towards the scene."""

    direction_world: tuple[float, float, float] = (0.3, 0.5, -0.8)
    intensity: float = 3.0
    ambient: float = 0.35
    shadows: bool = False


@dataclass(frozen=True)
class RenderResult:
    """``rgba`` (h, w, 4) uint8 straight alpha; ``depth_m`` (h, w) float32 distance along
    the optical axis, ``inf`` where nothing was drawn; ``viewport`` (x0, y0, w, h)."""

    rgba: np.ndarray
    depth_m: np.ndarray
    viewport: tuple[int, int, int, int]


def _to_pyrender_mesh(item: MeshItem):
    pyrender = _pyrender()
    import trimesh

    v = np.asarray(item.vertices_m, np.float64)
    f = np.asarray(item.faces, np.int64)
    if item.texture is not None and item.uv is not None:
        from PIL import Image

        tex = Image.fromarray(np.asarray(item.texture, np.uint8))
        visual = trimesh.visual.TextureVisuals(uv=np.asarray(item.uv, float), image=tex)
        tm = trimesh.Trimesh(v, f, visual=visual, process=False)
        material = pyrender.MetallicRoughnessMaterial(
            baseColorTexture=pyrender.Texture(source=np.asarray(item.texture, np.uint8), source_channels="RGB" if item.texture.shape[-1] == 3 else "RGBA"),
            metallicFactor=item.metallic, roughnessFactor=item.roughness)
        return pyrender.Mesh.from_trimesh(tm, material=material, smooth=item.smooth)
    tm = trimesh.Trimesh(v, f, process=False)
    if item.vertex_colors is not None:
        tm.visual.vertex_colors = np.asarray(item.vertex_colors)
        m = pyrender.Mesh.from_trimesh(tm, smooth=item.smooth)
    else:
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=np.asarray(item.color_rgba, float) / 255.0,
            metallicFactor=item.metallic, roughnessFactor=item.roughness)
        m = pyrender.Mesh.from_trimesh(tm, material=material, smooth=item.smooth)
    return m


class Renderer:
    """Reusable offscreen renderer. Not thread-safe: one per thread.

    ``render(meshes, cam, pose, viewport)`` draws ``meshes`` seen from ``pose`` into the
    pixel rectangle ``viewport = (x0, y0, w, h)`` of the full ``cam`` image.
    """

    def __init__(self):
        self._renderers: dict[tuple[int, int], object] = {}
        self._lock = threading.Lock()

    def _renderer(self, w: int, h: int):
        pyrender = _pyrender()

        key = (w, h)
        r = self._renderers.get(key)
        if r is None:
            if len(self._renderers) > 8:  # viewports change size; keep a bounded pool
                # EGL resizes framebuffers in place: reuse a context (creating one costs
                # ~100 ms) instead of closing the pool.
                old_key = next(iter(self._renderers))
                r = self._renderers.pop(old_key)
                r.viewport_width, r.viewport_height = w, h
            else:
                r = pyrender.OffscreenRenderer(w, h)
            self._renderers[key] = r
        return r

    def render(self, meshes: list[MeshItem], cam: CameraModel, pose: CameraPose,
               viewport: tuple[int, int, int, int] | None = None, light: Light | None = None,
               znear_m: float = 0.05, zfar_m: float = 5000.0, prepared=None) -> RenderResult:
        """Render meshes (or ``prepared`` pyrender meshes from ``prepare``) into a viewport."""
        pyrender = _pyrender()

        light = light or Light()
        x0, y0, w, h = viewport or (0, 0, cam.width_px, cam.height_px)
        w, h = int(w), int(h)
        scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0],
                               ambient_light=[light.ambient] * 3)
        nodes = [scene.add(m) for m in (prepared if prepared is not None else [_to_pyrender_mesh(m) for m in meshes])]
        # pyrender keeps mesh nodes in a set and draws them in its (address-dependent)
        # order; where two meshes meet at equal depth the first drawn wins. Drawing in the
        # order given makes a render the same in every process.
        scene._mesh_nodes = _NodesInOrder(nodes)
        pcam = pyrender.IntrinsicsCamera(fx=cam.fx, fy=cam.fy, cx=cam.cx - x0, cy=cam.cy - y0,
                                         znear=znear_m, zfar=zfar_m)
        T = np.eye(4)
        T[:3, :3] = pose.R_world_from_cam @ _CV_TO_GL
        T[:3, 3] = pose.position_m
        scene.add(pcam, pose=T)
        d = np.asarray(light.direction_world, float)
        d = d / np.linalg.norm(d)
        # pyrender's directional light shines along its local -z axis.
        z = -d
        x = np.cross([0.0, 0.0, 1.0], z)
        if np.linalg.norm(x) < 1e-6:
            x = np.array([1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        L = np.eye(4)
        L[:3, :3] = np.stack([x, y, z], axis=1)
        L[:3, 3] = pose.position_m
        scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=light.intensity), pose=L)
        flags = pyrender.RenderFlags.RGBA
        if light.shadows:
            flags |= pyrender.RenderFlags.SHADOWS_DIRECTIONAL
        with self._lock:
            color, depth = self._renderer(w, h).render(scene, flags=flags)
        depth = np.where(depth > 0, depth, np.inf).astype(np.float32)
        return RenderResult(np.asarray(color, np.uint8), depth, (int(x0), int(y0), w, h))

    @staticmethod
    def prepare(meshes: list[MeshItem]) -> list:
        """Convert meshes once for repeated renders of static geometry."""
        return [_to_pyrender_mesh(m) for m in meshes]

    def close(self) -> None:
        for r in self._renderers.values():
            try:
                r.delete()
            except Exception:
                pass
        self._renderers.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _NodesInOrder(list):
    """The set interface pyrender's ``Scene`` uses for its mesh nodes, in insertion order."""

    def add(self, node) -> None:
        if node not in self:
            self.append(node)

    def discard(self, node) -> None:
        if node in self:
            self.remove(node)


def vertex_normals(vertices_m: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) of a triangle mesh."""
    v = np.asarray(vertices_m, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):  # bincount per axis is much faster than np.add.at
        for ax in range(3):
            n[:, ax] += np.bincount(f[:, k], weights=fn[:, ax], minlength=len(v))
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def mesh_from_arrays(vertices_m: np.ndarray, faces: np.ndarray, vertex_colors: np.ndarray | None = None,
                     normals: np.ndarray | None = None, color_rgba=(180, 180, 180, 255),
                     metallic: float = 0.0, roughness: float = 0.9):
    """A pyrender mesh built straight from arrays (no trimesh processing), for geometry
    whose vertices change every frame (posed characters). ``vertices_m`` (n, 3) world
    metres, ``faces`` (m, 3), ``vertex_colors`` (n, 3|4) uint8 or None (then
    ``color_rgba``); ``normals`` (n, 3) or None (computed). Pass the result to
    ``Renderer.render(..., prepared=[mesh])``."""
    pyrender = _pyrender()

    v = np.asarray(vertices_m, np.float32)
    nrm = vertex_normals(v, faces) if normals is None else normals
    material = pyrender.MetallicRoughnessMaterial(
        alphaMode="OPAQUE", metallicFactor=metallic, roughnessFactor=roughness,
        baseColorFactor=[1.0, 1.0, 1.0, 1.0] if vertex_colors is not None else np.asarray(color_rgba, float) / 255.0)
    colors = None
    if vertex_colors is not None:
        colors = np.asarray(vertex_colors, np.float32) / 255.0
    prim = pyrender.Primitive(positions=v, normals=np.asarray(nrm, np.float32), color_0=colors,
                              indices=np.asarray(faces, np.uint32), material=material, mode=4)  # 4 = GL_TRIANGLES
    return pyrender.Mesh(primitives=[prim])
