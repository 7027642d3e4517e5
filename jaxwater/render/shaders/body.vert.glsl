#version 330
// Opaque pass: rigid bodies, instanced. One unit mesh per kind: sphere (side = 0), capsule
// (side = -1 / +1 for the two half spheres, moved apart by the half-length along local x),
// box (unit cube, scaled by the half extents).
in vec3 in_pos;
in vec3 in_normal;
in float in_side;
in vec3 i_position;
in vec4 i_quat;      // w, x, y, z
in vec3 i_size;
in vec3 i_color;
in float i_kind;     // 0 sphere, 1 capsule, 2 box
uniform mat4 view_proj;
uniform mat4 view;
out float v_eye_depth;
out vec3 v_normal;
out vec3 v_color;
out vec3 v_world;

vec3 qrot(vec4 q, vec3 v) {
    vec3 u = q.yzw;
    return v + 2.0 * cross(u, cross(u, v) + q.x * v);
}

void main() {
    vec3 local;
    vec3 n;
    if (i_kind > 1.5) {
        local = in_pos * i_size;
        n = in_normal / max(i_size, vec3(1e-6));
    } else {
        local = in_pos * i_size.x + vec3(in_side * i_size.y, 0.0, 0.0);
        n = in_normal;
    }
    vec4 q = i_quat / max(length(i_quat), 1e-12);
    v_world = i_position + qrot(q, local);
    v_normal = normalize(qrot(q, n));
    v_color = i_color;
    v_eye_depth = -(view * vec4(v_world, 1.0)).z;
    gl_Position = view_proj * vec4(v_world, 1.0);
}
