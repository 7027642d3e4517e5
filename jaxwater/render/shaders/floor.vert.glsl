#version 330
// Opaque pass: the sea floor / pool basin, flat-shaded triangles whose lit colour is computed
// once in Python (the floor never moves), so the fragment stage only adds the tile lines.
in vec3 in_pos;
in vec3 in_color;
uniform mat4 view_proj;
uniform mat4 view;
out vec3 v_world;
out float v_eye_depth;
out vec3 v_color;
void main() {
    v_world = in_pos;
    v_color = in_color;
    v_eye_depth = -(view * vec4(in_pos, 1.0)).z;
    gl_Position = view_proj * vec4(in_pos, 1.0);
}
