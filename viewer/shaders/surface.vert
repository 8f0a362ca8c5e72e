#version 330

uniform mat4 view;
uniform mat4 projection;

in vec3 position;
in vec3 normal;
in vec3 vertex_color;

out vec3 v_eye;
out vec3 v_normal;
out vec3 v_color;

void main() {
    vec4 eye = view * vec4(position, 1.0);
    v_eye = eye.xyz;
    v_normal = mat3(view) * normal;
    v_color = vertex_color;
    gl_Position = projection * eye;
}
