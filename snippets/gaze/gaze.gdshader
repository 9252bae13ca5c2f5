// stdgen gaze (Godot 4 spatial shader): composites the face layers of `stdgen face` with the iris moved by
// a look direction; see gaze.glsl for the conventions. Set the uniforms from gaze.json (output scales in
// UV) and yaw_pitch_deg from the animation. Yaw > 0 looks to the character's left (image right).
shader_type spatial;
render_mode blend_mix, cull_back;

uniform sampler2D base_skin : source_color, filter_linear, repeat_disable;
uniform sampler2D iris_layer : source_color, filter_linear, repeat_disable;
uniform sampler2D brow_lash : source_color, filter_linear, repeat_disable;
uniform sampler2D eye_mask : hint_default_black, filter_linear, repeat_disable;
uniform vec2 yaw_pitch_deg = vec2(0.0, 0.0);
uniform vec2 input_max_deg = vec2(30.0, 20.0);
uniform vec4 scales_left = vec4(0.0);
uniform vec4 scales_right = vec4(0.0);
uniform float split_u = 0.5;

// BEGIN stdgen_gaze (the same code in gaze.glsl and gaze.hlsl; tests/face_layers_snippets.rs checks)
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

void fragment() {
    float image_right = UV.x >= split_u ? 1.0 : 0.0;
    vec4 scales = image_right > 0.5 ? scales_right : scales_left;
    vec2 offset = stdgen_gaze_offset(yaw_pitch_deg.x, yaw_pitch_deg.y, scales, input_max_deg, image_right);
    vec4 base = texture(base_skin, UV);
    vec4 iris = texture(iris_layer, stdgen_iris_uv(UV, offset));
    float mask = texture(eye_mask, UV).r;
    vec4 over = texture(brow_lash, UV);
    vec3 color = mix(base.rgb, iris.rgb, iris.a * mask);
    color = mix(color, over.rgb, over.a);
    ALBEDO = color;
}
