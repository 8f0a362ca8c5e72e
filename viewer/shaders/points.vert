#version 330

uniform mat4 view;
uniform mat4 projection;
uniform float depth_offset;
uniform float point_size;

in vec3 position;

void main() {
    vec4 eye = view * vec4(position, 1.0);
    eye.xyz *= 1.0 - depth_offset;
    gl_Position = projection * eye;
    gl_PointSize = point_size;
}
