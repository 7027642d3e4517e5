#version 330
// Water pass, vertex stage: the solver's deformed vertices (a float texture, one texel per
// grid vertex: texel (iz, ix) holds vertex ix * nz + iz) plus the same wave sum as
// jaxwater.waves at each vertex's (x, z). Normals by central differences of the deformed grid
// plus the waves' analytic slope.
// The lighting terms that vary slowly (noise normal, fresnel, specular, refraction offset) are
// computed here per vertex, and so is everything linear in the world position (the foam and
// ripple texture coordinates): on llvmpipe (Mesa's CPU rasteriser) per-pixel work is the
// cost, every arithmetic operation of it measurably so.
#include "common.glsl"
uniform sampler2D positions;
uniform sampler2D normal_noise;  // rg: gradient of a tileable noise, mapped to [0, 1]
uniform ivec2 grid;              // (nx, nz)
uniform mat4 view;
uniform mat4 view_proj;
uniform vec3 eye;
uniform vec3 view_forward;
uniform int ortho;
uniform float normal_tile;
uniform vec2 normal_scroll;
uniform float normal_strength;
uniform vec3 sun_dir;
uniform float shininess;
uniform float refraction;      // screen-space offset per unit noise gradient
uniform float screen_flip;     // 1, or -1 when the frame is rendered upside down
uniform vec3 sky_color;
uniform vec3 sun_color;
uniform float specular;
uniform float foam_tile;       // world units per noise texture tile (foam)
uniform vec2 foam_scroll;      // world units per second
uniform vec4 pool;             // ripple texture rectangle: x0, z0, size_x, size_z
uniform float relief;          // shading by the deformed grid's normal (0: none)
out vec3 v_world;
out float v_eye_depth;
out vec2 v_grad;       // refraction offset: the noise gradient x refraction, in screen axes
out vec4 v_light;      // (1 - fresnel, fresnel * sky + specular * sun): col * x + yzw
out vec2 v_foam_uv;    // foam noise texture coordinate (scrolling)
out vec2 v_ripple_uv;  // ripple layer texture coordinate
out vec2 v_grid;       // the vertex's grid coordinates (ix, iz): the wireframe's lines

vec3 vertex(int ix, int iz) {
    ix = clamp(ix, 0, grid.x - 1);
    iz = clamp(iz, 0, grid.y - 1);
    return texelFetch(positions, ivec2(iz, ix), 0).xyz;
}

void main() {
    int ix = gl_VertexID / grid.y;
    int iz = gl_VertexID - ix * grid.y;
    vec3 p = vertex(ix, iz);
    vec3 w = wave_sample(p.xz);
    p.y += w.x;
    // tangents of the deformed grid by central differences, tilted by the wave's slope
    // (analytic, so the waves are evaluated once per vertex, not at every neighbour)
    vec3 tx = vertex(ix + 1, iz) - vertex(ix - 1, iz);
    vec3 tz = vertex(ix, iz + 1) - vertex(ix, iz - 1);
    tx.y += dot(w.yz, tx.xz);
    tz.y += dot(w.yz, tz.xz);
    vec3 n = cross(tz, tx);
    n = n / max(length(n), 1e-12);
    // relief: Lambert by the deformed (not the noise) normal, relative to flat water, so the
    // dent's slopes read; exactly 1 when relief = 0 (the paper's shader)
    float shade = max(1.0 + relief * (dot(n, sun_dir) - sun_dir.y), 0.0);

    vec2 g = textureLod(normal_noise, (p.xz + normal_scroll * time) / normal_tile, 0.0).rg;
    g = (g - 0.5) * 2.0;
    // (screen_flip = -1 when rendering upside down for a top-first readback, so the offset
    // points the same way on screen either way)
    v_grad = refraction * vec2(g.x, g.y * screen_flip);
    n = normalize(n + normal_strength * vec3(g.x, 0.0, g.y));
    vec3 v = ortho == 1 ? -view_forward : normalize(eye - p);
    float ndv = max(dot(n, v), 0.0);
    float fresnel = 0.02 + 0.98 * pow(1.0 - ndv, 5.0);  // Schlick, water F0 = 0.02
    vec3 h = normalize(sun_dir + v);
    float spec = pow(max(dot(n, h), 0.0), shininess);
    // mix(col, sky, fresnel) + sun * specular * spec, folded into one multiply-add per pixel
    v_light = vec4((1.0 - fresnel) * shade, fresnel * sky_color + (specular * spec) * sun_color);
    v_foam_uv = (p.xz + foam_scroll * time) / foam_tile;
    v_ripple_uv = (p.xz - pool.xy) / pool.zw;
    v_grid = vec2(ix, iz);

    v_world = p;
    v_eye_depth = -(view * vec4(p, 1.0)).z;
    gl_Position = view_proj * vec4(p, 1.0);
}
