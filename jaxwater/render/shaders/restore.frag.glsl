#version 330
// Opaque pass: put the floor's colour copy and eye depth back where the last frame's bodies
// were drawn (a scissored full-screen triangle; texel for texel, so the result is the
// floor's exactly).
uniform sampler2D floor_color;
uniform sampler2D floor_eye;
layout(location = 0) out vec4 scene;
layout(location = 1) out float eye;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    scene = texelFetch(floor_color, p, 0);
    eye = texelFetch(floor_eye, p, 0).r;
}
