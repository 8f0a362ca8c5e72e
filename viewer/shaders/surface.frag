#version 330

// Flat shading takes the face normal from screen-space derivatives of the eye position, so
// no per-face data is uploaded; smooth shading interpolates vertex normals. Faces are lit
// from both sides (an in-between may show an inner face for a moment).

uniform vec3 color;
uniform bool vertex_colors;  // the vertices' own colours instead of ``color``
uniform bool smooth_normals;
uniform vec3 light_directions[3];
uniform float light_intensities[3];
uniform float ambient;
uniform vec2 specular;  // strength, exponent (key light only)

in vec3 v_eye;
in vec3 v_normal;
in vec3 v_color;

out vec4 frag_color;

void main() {
    vec3 n = smooth_normals ? v_normal : cross(dFdx(v_eye), dFdy(v_eye));
    float len = length(n);
    n = len > 0.0 ? n / len : vec3(0.0, 0.0, 1.0);
    vec3 to_eye = normalize(-v_eye);
    if (dot(n, to_eye) < 0.0) {
        n = -n;
    }
    vec3 shade = vec3(ambient);
    for (int i = 0; i < 3; ++i) {
        shade += light_intensities[i] * max(dot(n, light_directions[i]), 0.0);
    }
    vec3 half_vector = normalize(light_directions[0] + to_eye);
    float highlight = specular.x * pow(max(dot(n, half_vector), 0.0), specular.y);
    vec3 base = vertex_colors ? v_color : color;
    frag_color = vec4(clamp(base * shade + highlight, 0.0, 1.0), 1.0);
}
