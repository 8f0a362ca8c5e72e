"""Headless rendering of morphs (moderngl on EGL), frame sequences, contact sheets, videos,
the report's figures, and golden-image comparison for tests (:mod:`viewer.testing`).

    with viewer.Renderer(640, 480, samples=4) as r:
        color, depth = r.render(mesh, viewer.Camera.fit(mesh.bounds, (-1, 1, -0.5)))
"""

from . import constants, testing, video
from .camera import Camera
from .context import GLError, ViewerError, check_gl, context_available, create_context
from .figures import FIGURES, DemoRender, demo_morph, demo_render, gallery
from .model import Model, as_model, mesh_model, morph_model, sampling_model
from .png import encode_png, read_png, write_png
from .renderer import Renderer, Scene
from .sequence import render_sequence, sequence_bounds, sequence_camera, sequence_points
from .sheet import contact_sheet, save_image
from .style import SHADED, WIREFRAME, Style
from .video import write_video

__all__ = [
    "FIGURES", "SHADED", "WIREFRAME", "Camera", "constants", "video", "DemoRender", "GLError", "Model", "Renderer", "Scene", "Style",
    "ViewerError", "as_model", "check_gl", "contact_sheet", "context_available", "create_context", "demo_morph",
    "demo_render", "encode_png", "gallery", "mesh_model", "morph_model", "read_png", "render_sequence",
    "sampling_model", "save_image", "sequence_bounds", "sequence_camera", "sequence_points", "testing", "write_png",
    "write_video",
]
