#version 330

uniform vec3 color;

out vec4 frag_color;

void main() {
    vec2 p = 2.0 * gl_PointCoord - 1.0;
    if (dot(p, p) > 1.0) {
        discard;  // round dots
    }
    frag_color = vec4(color, 1.0);
}
