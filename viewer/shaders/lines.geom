#version 330

// Each segment becomes a screen-aligned quad `width` pixels wide, extended by half the width
// at both ends so that consecutive segments join without gaps (core profiles do not
// guarantee wide lines).

layout(lines) in;
layout(triangle_strip, max_vertices = 4) out;

uniform vec2 viewport;  // pixels
uniform float width;    // pixels

void emit(vec4 p, vec2 offset_pixels) {
    gl_Position = p + vec4(offset_pixels / (0.5 * viewport) * p.w, 0.0, 0.0);
    EmitVertex();
}

void main() {
    vec4 a = gl_in[0].gl_Position;
    vec4 b = gl_in[1].gl_Position;
    if (a.w <= 0.0 || b.w <= 0.0) {
        return;  // behind the eye: the near plane encloses what is drawn, so this is rare
    }
    vec2 sa = a.xy / a.w * 0.5 * viewport;
    vec2 sb = b.xy / b.w * 0.5 * viewport;
    vec2 d = sb - sa;
    float len = length(d);
    vec2 along = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    vec2 across = vec2(-along.y, along.x) * (0.5 * width);
    along *= 0.5 * width;
    emit(a, -along + across);
    emit(a, -along - across);
    emit(b, along + across);
    emit(b, along - across);
    EndPrimitive();
}
