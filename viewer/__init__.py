"""Headless rendering of morphs (moderngl on EGL) and golden-image comparison."""

from .camera import Camera
from .context import GLError, ViewerError, check_gl, context_available, create_context
from .model import Model, as_model, morph_model
from .renderer import Renderer, Scene
from .style import SHADED, WIREFRAME, Style
from .png import encode_png, read_png, write_png
from .sequence import render_sequence, sequence_bounds, sequence_camera
