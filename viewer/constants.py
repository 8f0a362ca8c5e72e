"""Defaults and tolerances of the viewer, in one place."""

#: The default view direction of :func:`viewer.Camera.fit` callers (from the eye towards the
#: target): from the front (-y), to the right (+x) and above (+z) of the object, z up.
DEFAULT_VIEW = (-0.55, 1.0, -0.45)
#: Vertical field of view of the default camera, degrees.
DEFAULT_FOV_Y = 30.0
#: Extra room around a fitted box: its bounding distance is multiplied by this.
FIT_MARGIN = 1.04
#: Near and far planes computed from bounds are padded by this fraction of the depth range.
PLANE_PADDING = 0.02
#: The near plane is never closer than this fraction of the far plane (depth precision).
MIN_NEAR_FRACTION = 1e-4

#: Lines and points are drawn this fraction of their eye distance closer to the eye (their
#: screen position does not change), so that they win the depth test against the faces they
#: lie on; features are drawn closer than the wireframe, points closer than both.
WIRE_DEPTH_OFFSET = 1.5e-3
FEATURE_DEPTH_OFFSET = 3e-3
POINT_DEPTH_OFFSET = 4.5e-3

#: A sampling vertex, or an edge's midpoint, lies on a sharp edge within this fraction of
#: the bounding-box diagonal (adjusted vertices are on it to float64 rounding).
ON_FEATURE_TOLERANCE = 1e-7

#: Golden-image comparison: per-channel difference (0..255) a pixel may have, and the
#: fraction of pixels allowed over it.
GOLDEN_ATOL = 3
GOLDEN_MAX_FRACTION = 0.001
#: Goldens are at most this many pixels on a side.
GOLDEN_MAX_SIDE = 256

#: PNG encoding: zlib level and strategy (run-length matches after the "up" filter: rendered
#: frames are mostly flat background and smooth gradients, and it is several times faster
#: than the default strategy at a similar size).
PNG_LEVEL = 1
#: H.264 encoding threads, whatever the cores: x264's output depends on its thread count,
#: so a fixed one makes a video the same bytes on every machine and in every batch worker
#: (one held to a single core included).
VIDEO_THREADS = 4
#: GIF frames (the fallback when imageio-ffmpeg is absent) are scaled to at most this width.
GIF_MAX_WIDTH = 960

#: Objects whose bounding-box diagonals differ by more than this factor are warned about
#: when one camera frames a sequence of both (the smaller one would be a speck).
SIZE_RATIO_WARNING = 10.0
