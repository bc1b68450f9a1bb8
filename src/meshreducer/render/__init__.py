"""The OpenGL 3.3 renderer (moderngl): GPU-skinned drawing of a `Model`, and headless rendering to images.

Only this package imports moderngl; the model knows nothing of the GPU.
"""

from __future__ import annotations

from .camera import Camera
from .headless import GLUnavailableError, create_offscreen_context, render_image, render_strip
from .renderer import GpuModel, Renderer

__all__ = [
    "Camera",
    "GLUnavailableError",
    "GpuModel",
    "Renderer",
    "create_offscreen_context",
    "render_image",
    "render_strip",
]
