#version 330
// Opaque pass: bodies in flat colour with soft lighting and a little gloss.
#include "lighting.glsl"
in vec3 v_normal;
in vec3 v_color;
in vec3 v_world;
in float v_eye_depth;
uniform vec3 eye;
uniform vec3 view_forward;
uniform int ortho;
#include "opaque_targets.glsl"
void main() {
    vec3 n = normalize(v_normal);
    vec3 v = ortho == 1 ? -view_forward : normalize(eye - v_world);
    vec3 h = normalize(sun_dir + v);
    float spec = pow(max(dot(n, h), 0.0), 40.0) * 0.25;
    float rim = pow(1.0 - max(dot(n, v), 0.0), 3.0) * 0.15;
    frag_eye = v_eye_depth;
    frag = frag_copy = vec4(shade_lambert(v_color, n) + spec + rim, 1.0);
}
