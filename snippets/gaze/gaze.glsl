#version 450
// stdgen gaze (GLSL 4.50, Vulkan): composites the face layers of `stdgen face` with the iris moved by a
// look direction. Inputs: the four layers (base_skin, iris, brow_lash as RGBA; eye_mask as R8), the face
// UV (the front camera's projection: u right, v down) and the per-eye range maps from gaze.json
// (`horizontal_outer/inner`, `vertical_up/down` `output_scale` in UV; `input_max_deg`).
// Layering: base skin, then the iris sampled at uv - offset and clipped by the eye mask at uv, then the
// brow/lash overlay. Yaw > 0 looks to the character's left (image right), pitch > 0 looks up.

layout(location = 0) in vec2 v_uv;
layout(location = 0) out vec4 o_color;

layout(set = 0, binding = 0) uniform texture2D t_base_skin;
layout(set = 0, binding = 1) uniform texture2D t_iris;
layout(set = 0, binding = 2) uniform texture2D t_brow_lash;
layout(set = 0, binding = 3) uniform texture2D t_eye_mask;
layout(set = 0, binding = 4) uniform sampler s_linear_clamp;

layout(set = 0, binding = 5) uniform Gaze {
    // x yaw, y pitch (degrees).
    vec2 yaw_pitch_deg;
    // x horizontal, y vertical input maxima (degrees).
    vec2 input_max_deg;
    // Output scales of the image-left eye: x outer, y inner, z up, w down (UV).
    vec4 scales_left;
    // The same for the image-right eye.
    vec4 scales_right;
    // u of the face's centre column: fragments right of it belong to the image-right eye.
    float split_u;
} gaze;

// BEGIN stdgen_gaze (the same code in gaze.hlsl and gaze.gdshader; tests/face_layers_snippets.rs checks)
float stdgen_range_map(float angle_deg, float input_max_deg, float output_scale) {
    return clamp(abs(angle_deg) / max(input_max_deg, 0.001), 0.0, 1.0) * output_scale;
}

// VRM-1.0-lookAt-style piecewise-linear maps; scales: x outer, y inner, z up, w down.
vec2 stdgen_gaze_offset(float yaw_deg, float pitch_deg, vec4 scales, vec2 input_max, float image_right) {
    bool outward = (yaw_deg >= 0.0) == (image_right > 0.5);
    float h = stdgen_range_map(yaw_deg, input_max.x, outward ? scales.x : scales.y);
    float v = pitch_deg >= 0.0 ? -stdgen_range_map(pitch_deg, input_max.y, scales.z)
                               : stdgen_range_map(pitch_deg, input_max.y, scales.w);
    return vec2(yaw_deg >= 0.0 ? h : -h, v);
}

// Where to sample the iris layer for a fragment at uv.
vec2 stdgen_iris_uv(vec2 uv, vec2 offset) {
    return uv - offset;
}
// END stdgen_gaze

void main() {
    float image_right = v_uv.x >= gaze.split_u ? 1.0 : 0.0;
    vec4 scales = image_right > 0.5 ? gaze.scales_right : gaze.scales_left;
    vec2 offset = stdgen_gaze_offset(gaze.yaw_pitch_deg.x, gaze.yaw_pitch_deg.y, scales,
                                     gaze.input_max_deg, image_right);
    vec4 base = texture(sampler2D(t_base_skin, s_linear_clamp), v_uv);
    vec4 iris = texture(sampler2D(t_iris, s_linear_clamp), stdgen_iris_uv(v_uv, offset));
    float mask = texture(sampler2D(t_eye_mask, s_linear_clamp), v_uv).r;
    vec4 over = texture(sampler2D(t_brow_lash, s_linear_clamp), v_uv);
    vec3 color = mix(base.rgb, iris.rgb, iris.a * mask);
    color = mix(color, over.rgb, over.a);
    o_color = vec4(color, base.a);
}
