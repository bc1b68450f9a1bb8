"""Rendering without a display: a standalone EGL context (Mesa's llvmpipe without a GPU) and an fbo.

`render_image` is what `meshreducer render`, the tests and the README's screenshots use.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
from collections.abc import Sequence

import numpy as np
from PIL import Image

from ..anim import pose_model
from ..model import Animation, Model
from .camera import Camera
from .renderer import Renderer

log = logging.getLogger(__name__)

BACKGROUND = (0.18, 0.19, 0.22)


class GLUnavailableError(RuntimeError):
    """No OpenGL 3.3 core context could be created (EGL or Mesa's drivers missing)."""


def create_offscreen_context():
    """A standalone OpenGL 3.3 core context through EGL: needs no window system, only libEGL + Mesa."""
    try:
        import moderngl

        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as e:  # moderngl raises bare Exceptions for every way EGL can fail
        raise GLUnavailableError(
            f"cannot create an OpenGL 3.3 context through EGL ({e}); "
            "install Mesa (Debian: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)"
        ) from e


def release_offscreen_context(ctx) -> None:
    """Release a context of `create_offscreen_context` and leave the thread with no EGL context
    current, so that it can make another API's context current afterwards (Qt's GLX on xcb fails
    while an EGL context is current on the same thread)."""
    ctx.release()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libEGL.so.1").eglReleaseThread()


def pose_matrices(
    model: Model, animation: Animation | str | int | None, frame: float | None, time: float | None
) -> np.ndarray | None:
    """Skinning matrices (B, 4, 4) of `animation` at `frame` or `time` seconds (frame 0 when neither)."""
    if frame is not None and time is not None:
        raise ValueError("give a frame or a time, not both")
    if animation is None:
        if frame is not None or time is not None:
            raise ValueError("a frame or a time needs an animation")
        return None
    if frame is not None:
        return pose_model(model, animation, None, frame=float(frame))
    return pose_model(model, animation, float(time or 0.0))


def posed_bbox(model: Model, bone_matrices: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the reference pose and of the posed mesh together, so a moving model stays in view."""
    lo, hi = model.mesh.bbox()
    mesh = model.mesh
    if bone_matrices is None or mesh.bone_ids is None or len(mesh.triangles) == 0:
        return lo, hi
    used = np.unique(mesh.triangles)
    ids = np.clip(mesh.bone_ids[used], 0, len(bone_matrices) - 1)
    blend = np.einsum("nk,nkij->nij", mesh.bone_weights[used], bone_matrices[ids])
    posed = np.einsum("nij,nj->ni", blend[:, :3, :3], mesh.positions[used]) + blend[:, :3, 3]
    return np.minimum(lo, posed.min(axis=0)), np.maximum(hi, posed.max(axis=0))


def render_image(
    model: Model,
    *,
    size: Sequence[int] = (800, 600),
    mode: str = "textured",
    animation: Animation | str | int | None = None,
    frame: float | None = None,
    time: float | None = None,
    yaw: float = 30.0,
    pitch: float = 20.0,
    ctx=None,
    show_bones: bool = False,
    samples: int = 4,
    camera: Camera | None = None,
    bone_matrices: np.ndarray | None = None,
    model_matrix: np.ndarray | None = None,
    background: Sequence[float] = BACKGROUND,
) -> Image.Image:
    """Draw `model` into an offscreen framebuffer and return it as an RGB image (top row first).

    `animation` is an attached animation (object, name or index) posed at `frame` (fractional allowed)
    or at `time` seconds (looping); `bone_matrices` (B, 4, 4) gives the skinning matrices directly instead. The camera
    frames the model's box from (`yaw`, `pitch`) degrees unless `camera` is given. `samples` is the
    multisampling (clamped to what the driver offers; 0 for none). A context is created and released
    when `ctx` is None.
    """
    width, height = (int(v) for v in size)
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, not {width}x{height}")
    if bone_matrices is None:
        bone_matrices = pose_matrices(model, animation, frame, time)
    if camera is None:
        lo, hi = posed_bbox(model, bone_matrices)
        camera = Camera.frame(lo, hi, up_axis=model.up_axis, yaw=yaw, pitch=pitch)

    own_ctx = ctx is None
    if own_ctx:
        ctx = create_offscreen_context()
    renderer = gpu = None
    targets = []
    try:
        samples = min(max(int(samples), 0), int(ctx.max_samples))
        msaa = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer((width, height), 4, samples=samples)],
            depth_attachment=ctx.depth_renderbuffer((width, height), samples=samples),
        )
        targets.append(msaa)
        resolved = msaa
        if samples > 0:
            resolved = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 4)])
            targets.append(resolved)
        renderer = Renderer(ctx)
        gpu = renderer.upload(model)
        msaa.use()
        renderer.clear(tuple(background))
        renderer.draw(
            gpu,
            camera,
            (width, height),
            bone_matrices=bone_matrices,
            mode=mode,
            model_matrix=model_matrix,
            show_bones=show_bones,
        )
        if resolved is not msaa:
            ctx.copy_framebuffer(resolved, msaa)
        data = resolved.read(components=3, alignment=1)
    finally:
        if gpu is not None:
            gpu.release()
        if renderer is not None:
            renderer.release()
        for fbo in targets:
            for attachment in (*fbo.color_attachments, fbo.depth_attachment):
                if attachment is not None:
                    attachment.release()
            fbo.release()
        if own_ctx:
            release_offscreen_context(ctx)
    # GL's rows start at the bottom; images' at the top.
    return Image.frombytes("RGB", (width, height), data).transpose(Image.Transpose.FLIP_TOP_BOTTOM)


def render_strip(
    models: Sequence[Model],
    labels: Sequence[str],
    *,
    size: Sequence[int] = (400, 300),
    modes: Sequence[str] = ("textured",),
    animation: Animation | str | int | None = None,
    frame: float | None = None,
    yaw: float = 30.0,
    pitch: float = 20.0,
    zoom: float = 1.0,
    **options,
) -> Image.Image:
    """`models` drawn side by side, left to right, each panel `size` and under its label; one row per
    draw mode in `modes`. One pose, and one camera for all: the one that frames the first model (LOD0)
    at that pose, moved closer by `zoom` < 1, so that the others compare. `options` are
    `render_image`'s. One context serves every panel.
    """
    from PIL import ImageDraw

    if len(models) != len(labels) or not models or not modes:
        raise ValueError("give one label per model, at least one model and at least one mode")
    width, height = (int(v) for v in size)
    first = models[0]
    lo, hi = posed_bbox(first, pose_matrices(first, animation, frame, None))
    camera = Camera.frame(lo, hi, up_axis=first.up_axis, yaw=yaw, pitch=pitch)
    camera.zoom(zoom)
    strip = Image.new("RGB", (width * len(models), height * len(modes)))
    ctx = create_offscreen_context()
    try:
        for row, mode in enumerate(modes):
            for column, (model, label) in enumerate(zip(models, labels, strict=True)):
                panel = render_image(
                    model, size=size, mode=mode, animation=animation, frame=frame, camera=camera, ctx=ctx,
                    **options,
                )  # fmt: skip
                if row == 0:
                    ImageDraw.Draw(panel).text((10, 8), label, fill=(235, 235, 235))
                strip.paste(panel, (column * width, row * height))
    finally:
        release_offscreen_context(ctx)
    return strip
