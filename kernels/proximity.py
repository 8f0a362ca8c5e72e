"""Closest points on a Warp BVH mesh: one thread per query point."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def closest_faces(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    max_dist: float,
    out_face: wp.array(dtype=wp.int32),
):
    """Index of the triangle closest to each point, -1 where none lies within ``max_dist``."""
    i = wp.tid()
    query = wp.mesh_query_point_no_sign(mesh, points[i], max_dist)
    if query.result:
        out_face[i] = query.face
    else:
        out_face[i] = -1
