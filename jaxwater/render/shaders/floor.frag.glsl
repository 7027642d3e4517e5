#version 330
// Opaque pass: the floor's lit colour with faint tile lines (they show the water's refraction).
in vec3 v_world;
in float v_eye_depth;
in vec3 v_color;
// the opaque pass's three targets: the frame, the copy the water refracts, and the eye depth
// the water's thickness is measured against (so no copy is made between the two passes)
layout(location = 0) out vec4 frag;
layout(location = 1) out vec4 frag_copy;
layout(location = 2) out float frag_eye;
void main() {
    vec2 cell = abs(fract(v_world.xz) - 0.5);
    float grout = step(0.47, max(cell.x, cell.y));
    // fade the lines out where a tile gets small on screen (no moire on the far deck)
    grout *= clamp(2.0 - 25.0 * max(fwidth(v_world.x), fwidth(v_world.z)), 0.0, 1.0);
    frag_eye = v_eye_depth;
    frag = frag_copy = vec4(v_color * (1.0 - 0.15 * grout), 1.0);
}
