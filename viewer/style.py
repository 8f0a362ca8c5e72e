"""How an object is drawn: shading, overlays and colours."""

from dataclasses import dataclass, fields, replace

import numpy as np

#: Surface shadings: creased (area-weighted vertex normals split at the object's creases:
#: a sampling's feature edges, a mesh's sharp edges, so faces between them shade smoothly
#: and the edges read crisp), faceted (per-face normals from screen-space derivatives),
#: smooth (vertex normals, area-weighted, never split), or no surface at all (overlays only).
SHADINGS = ("creased", "flat", "smooth", "none")

#: The fixed light rig, in eye space (x right, y up, z towards the viewer): (direction
#: towards the light, intensity). A key light above left, a fill from the right, a top light.
#: A face turned up towards the key light gets about 0.9 in all (ambient included), so that
#: the surface colour stays a colour there rather than white; the top light is faint, to
#: tell upward faces from those facing the viewer, not to wash them out.
LIGHTS = (
    ((-0.45, 0.55, 0.70), 0.55),
    ((0.70, 0.05, 0.55), 0.26),
    ((0.00, 0.95, 0.15), 0.07),
)
#: Light reaching every surface, whatever its orientation.
AMBIENT = 0.26
#: Strength and exponent of the key light's highlight.
SPECULAR = (0.12, 40.0)


def _color(name, value):
    try:
        c = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an RGB triple of numbers in [0, 1], got {value!r}") from None
    if c.shape != (3,) or not np.all((c >= 0.0) & (c <= 1.0)):
        raise ValueError(f"{name} must be an RGB triple of numbers in [0, 1], got {np.asarray(value).tolist()}")
    return tuple(float(x) for x in c)


@dataclass(frozen=True)
class Style:
    """Drawing options of one object. Colours are RGB triples in [0, 1]; widths and sizes in pixels.

    Attributes
    ----------
    shading : "creased" (default), "flat", "smooth" or "none", see :data:`SHADINGS`
    color : surface colour
    background : image background (of the first object's style, when several are drawn);
        it is rounded to whole 8-bit levels, so background pixels are exactly
        :attr:`background_u8`
    wireframe : draw the edges: a sampling's grid quads (not the triangles' split edges),
        a plain mesh's triangle edges
    wire_color, wire_width
    diagonals : with ``wireframe``, a sampling's diagonals (and the spokes of quads split
        into four) in ``diagonal_color``
    features : draw sharp edges bold: a mesh's sharp edges (dihedral angle), a sampling's
        grid edges that lie on its sharp edges after adjustment
    feature_color, feature_width
    points : draw a sampling's moved vertices (those adjustment put on a feature)
    point_color, point_size
    axis : draw the axis polyline (on top of the surface, where it would be hidden)
    axis_color, axis_width
    frames : with ``axis``, a tripod at each section: e1 red, e2 green, e3 blue
    frame_size : tripod arm length, a fraction of the object's bounding-box diagonal
    cull_back_faces : skip faces seen from behind (about halves the drawing time): None
        (default) culls closed, outward-wound objects only (samplings, morphs, and meshes
        that are watertight, consistently wound and of positive volume); True always (holes
        show in open or inside-out meshes); False never
    """

    shading: str = "creased"
    color: tuple = (0.72, 0.77, 0.86)
    background: tuple = (1.0, 1.0, 1.0)
    wireframe: bool = False
    wire_color: tuple = (0.10, 0.11, 0.14)
    wire_width: float = 1.0
    diagonals: bool = True
    diagonal_color: tuple = (0.05, 0.40, 0.95)
    features: bool = False
    feature_color: tuple = (0.85, 0.10, 0.08)
    feature_width: float = 3.0
    points: bool = False
    point_color: tuple = (1.0, 0.55, 0.0)
    point_size: float = 5.0
    axis: bool = False
    axis_color: tuple = (0.05, 0.05, 0.05)
    axis_width: float = 2.0
    frames: bool = True
    frame_size: float = 0.08
    cull_back_faces: bool = None

    def __post_init__(self):
        if self.shading not in SHADINGS:
            raise ValueError(f"shading must be one of {SHADINGS}, got {self.shading!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "background" or f.name.endswith("color"):
                object.__setattr__(self, f.name, _color(f.name, value))
            elif f.name == "cull_back_faces":
                if value not in (None, True, False):
                    raise ValueError(f"cull_back_faces must be None, True or False, got {value!r}")
            elif f.name.endswith(("_width", "_size")):
                if isinstance(value, bool) or not np.isfinite(float(value)) or float(value) <= 0.0:
                    raise ValueError(f"{f.name} must be a positive number, got {value!r}")
                object.__setattr__(self, f.name, float(value))

    @property
    def background_u8(self):
        """``(3,) uint8`` the background as written into images."""
        return np.round(np.asarray(self.background) * 255.0).astype(np.uint8)

    def replace(self, **changes):
        """A copy with ``changes`` applied (validated like the constructor)."""
        return replace(self, **changes)


#: Shaded surface only.
SHADED = Style()
#: Shaded surface with the grid's quads, diagonals, sharp edges bold and moved vertices.
WIREFRAME = Style(wireframe=True, features=True, points=True)
