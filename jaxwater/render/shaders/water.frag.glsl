#version 330
// Water pass, fragment stage: the paper's water shader (the values of its Unity project).
//   depth fade(d) = saturate((scene eye depth - water eye depth) / d)
//   colour        = lerp(shallow, deep, depth fade(depth_distance = 10))
//   foam          = step(depth fade(foam_distance = 0.5) * foam_amount (1.1), scrolling noise)
//   refraction of the opaque scene colour by noise normals, fresnel and specular;
//   ripples       = a top-down particle layer, smoothstep-cut at 0.85 and blended as foam.
// The slowly varying terms come from the vertex stage.
// Compiled in variants by #define (the loader puts them after #version): llvmpipe runs both
// sides of every branch, uniform or not, so only a compile-time switch saves work.
//   FOAM:    the foam lines (the renderer leaves them out for triangles deep enough and far
//            enough from every opaque surface that the step is 0 there);
//   RIPPLES: the ripple layer (left out for triangles away from every live ring);
//   WIREFRAME: the grid's edges drawn on the surface (only when Style.wireframe > 0).
uniform sampler2D scene_color;
uniform sampler2D scene_eye;     // r: the opaque pass's eye depth (float)
uniform sampler2D foam_noise;   // r: gradient noise in [0, 1]
uniform sampler2D ripple_tex;
uniform vec2 viewport;

uniform vec3 shallow_color;
uniform vec3 deep_color;
uniform float depth_distance;
uniform float shallow_alpha;
uniform float deep_alpha;
uniform vec3 foam_color;
uniform float foam_distance;
uniform float foam_amount;
uniform float ripple_cutoff;
uniform float wireframe;        // line opacity
uniform vec3 wireframe_color;
uniform float wireframe_width;  // pixels

in float v_eye_depth;
in vec2 v_grad;
in vec4 v_light;
in vec2 v_foam_uv;
in vec2 v_ripple_uv;
#if WIREFRAME
in vec2 v_grid;
#endif
out vec4 frag;

void main() {
    vec2 uv = gl_FragCoord.xy / viewport;
    float thickness = texture(scene_eye, uv).r - v_eye_depth;
    float fade = clamp(thickness / depth_distance, 0.0, 1.0);
    vec3 water = mix(shallow_color, deep_color, fade);

    // refraction: the opaque scene at an offset that shrinks to 0 where the water is thin,
    // so bodies at the water line do not bleed into it
    vec3 scene = texture(scene_color, uv + v_grad * clamp(thickness, 0.0, 1.0)).rgb;
    vec3 col = mix(scene, water, mix(shallow_alpha, deep_alpha, fade));
    col = col * v_light.x + v_light.yzw;  // fresnel towards the sky, the sun's specular

    float foam = 0.0;
#if FOAM
    // foam lines where the water is thin: step(fade(0.5) * 1.1, noise), anti-aliased on the
    // foam side of the step only, so noise below the cut-off never makes foam (as in step)
    float foam_fade = clamp(thickness / foam_distance, 0.0, 1.0) * foam_amount;
    float noise = texture(foam_noise, v_foam_uv).r;
    float aa = max(fwidth(noise), 1e-3);
    foam = smoothstep(foam_fade, foam_fade + aa, noise);
#endif
#if RIPPLES
    float r = texture(ripple_tex, v_ripple_uv).r;
    foam = max(foam, smoothstep(1.0 - ripple_cutoff, ripple_cutoff, r));
#endif
    col = mix(col, foam_color, foam);
#if WIREFRAME
    // grid lines where ix, iz or ix + iz is a whole number (the quads' edges and the cells'
    // diagonals, from b = (ix + 1, iz) to c = (ix, iz + 1)), a constant width on screen
    vec3 g = vec3(v_grid, v_grid.x + v_grid.y);
    vec3 dist = abs(fract(g + 0.5) - 0.5) / max(fwidth(g), vec3(1e-6));
    vec3 on = 1.0 - smoothstep(vec3(0.5 * wireframe_width - 0.5), vec3(0.5 * wireframe_width + 0.5), dist);
    col = mix(col, wireframe_color, wireframe * max(max(on.x, on.y), 0.5 * on.z));
#endif
    frag = vec4(col, 1.0);
}
