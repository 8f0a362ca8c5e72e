"""All tolerances in one place, relative to the size of the object unless said otherwise."""

#: A half-line starts this far (times the mesh's bounding-box diagonal) past its origin on
#: the axis, so that an axis lying on a face does not hit that face at t = 0.
RAY_OFFSET = 1e-7

#: A half-line crosses a triangle of the wide tree where all the crossing's barycentric
#: weights are at least ``-CROSSING_TOLERANCE``, so that a half-line through a shared edge
#: meets one of its two triangles.
CROSSING_TOLERANCE = 1e-10

#: Points closer than this (times the axis's bounding-box diagonal) are duplicates.
AXIS_DUPLICATE = 1e-12

#: Two consecutive axis segments whose directions' cosine is below ``-1 + AXIS_REVERSAL``
#: fold back on themselves: the axis reverses and has no normal plane there.
AXIS_REVERSAL = 1e-12

#: Quaternions whose cosine exceeds this are interpolated linearly, then renormalised.
SLERP_LINEAR = 1.0 - 1e-12

#: The default axis runs between these fractions of the way from the centroid to the
#: surface along the principal direction, so both extremities stay inside the mesh.
DEFAULT_AXIS_REACH = 0.6

#: Largest grid ``sections * angles`` accepted before memory is estimated (half-lines).
MAX_HALF_LINES = 64 * 1024 * 1024

#: Default dihedral threshold, degrees between the two face normals, for a sharp edge.
SHARP_ANGLE = 30.0

#: Default angle defect, radians, above which a vertex on no sharp edge is a conic apex.
CONIC_DEFECT = 0.5

#: A triangle of an input mesh whose area is at most this (times the square of the
#: bounding-box diagonal of its triangles) is degenerate and dropped when the mesh is loaded.
DEGENERATE_AREA = 0.5e-14

#: Input vertices whose positions round to the same multiple of this (times the
#: bounding-box diagonal) are one vertex. Zero: only exactly equal positions merge, as the
#: copies a file makes of a vertex along a texture seam or per triangle (OBJ per-corner
#: UVs, STL, glTF) hold the same digits, and any tolerance would merge the vertices of a
#: mesh finer than it.
VERTEX_MERGE = 0.0

#: A sampling whose Hausdorff distance to its object exceeds this share of the object's
#: diagonal misrepresents it (:class:`morph.SamplingWarning`).
FAITHFUL_HAUSDORFF = 0.01

#: A sampling that reaches less than this share of its object's surface misrepresents it.
FAITHFUL_REACHED = 0.98

#: Two crossings of one half-line this close (times the mesh's diagonal) are one: a half-line
#: through an edge or a vertex meets its triangles at the same distance.
CROSSING_GAP = 1e-9
