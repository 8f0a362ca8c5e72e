#version 330

// Moving a point towards the eye along its own view ray keeps its place in the image and
// brings it in front of the faces it lies on.

uniform mat4 view;
uniform mat4 projection;
uniform float depth_offset;

in vec3 position;

void main() {
    vec4 eye = view * vec4(position, 1.0);
    eye.xyz *= 1.0 - depth_offset;
    gl_Position = projection * eye;
}
