#version 330
// Opaque pass: the floor's lit colour with faint tile lines (they show the water's refraction).
in vec3 v_world;
in float v_eye_depth;
in vec3 v_color;
#include "opaque_targets.glsl"
void main() {
    vec2 cell = abs(fract(v_world.xz) - 0.5);
    float grout = step(0.47, max(cell.x, cell.y));
    // fade the lines out where a tile gets small on screen (no moire on the far deck)
    grout *= clamp(2.0 - 25.0 * max(fwidth(v_world.x), fwidth(v_world.z)), 0.0, 1.0);
    frag_eye = v_eye_depth;
    frag = frag_copy = vec4(v_color * (1.0 - 0.15 * grout), 1.0);
}
