// stdgen gaze (HLSL, e.g. an Unreal custom material node or a D3D pixel shader): composites the face
// layers of `stdgen face` with the iris moved by a look direction; see gaze.glsl for the conventions.
// Layering: base skin, then the iris sampled at uv - offset and clipped by the eye mask at uv, then the
// brow/lash overlay. Yaw > 0 looks to the character's left (image right), pitch > 0 looks up.

Texture2D t_base_skin : register(t0);
Texture2D t_iris : register(t1);
Texture2D t_brow_lash : register(t2);
Texture2D t_eye_mask : register(t3);
SamplerState s_linear_clamp : register(s0);

cbuffer Gaze : register(b0) {
    float2 yaw_pitch_deg;  // x yaw, y pitch (degrees)
    float2 input_max_deg;  // x horizontal, y vertical input maxima (degrees)
    float4 scales_left;    // image-left eye: x outer, y inner, z up, w down (UV)
    float4 scales_right;   // image-right eye
    float split_u;         // u of the face's centre column
};

// BEGIN stdgen_gaze (the same code in gaze.glsl and gaze.gdshader; tests/face_layers_snippets.rs checks)
float stdgen_range_map(float angle_deg, float input_max_deg, float output_scale) {
    return clamp(abs(angle_deg) / max(input_max_deg, 0.001), 0.0, 1.0) * output_scale;
}

// VRM-1.0-lookAt-style piecewise-linear maps; scales: x outer, y inner, z up, w down.
float2 stdgen_gaze_offset(float yaw_deg, float pitch_deg, float4 scales, float2 input_max, float image_right) {
    bool outward = (yaw_deg >= 0.0) == (image_right > 0.5);
    float h = stdgen_range_map(yaw_deg, input_max.x, outward ? scales.x : scales.y);
    float v = pitch_deg >= 0.0 ? -stdgen_range_map(pitch_deg, input_max.y, scales.z)
                               : stdgen_range_map(pitch_deg, input_max.y, scales.w);
    return float2(yaw_deg >= 0.0 ? h : -h, v);
}

// Where to sample the iris layer for a fragment at uv.
float2 stdgen_iris_uv(float2 uv, float2 offset) {
    return uv - offset;
}
// END stdgen_gaze

float4 stdgen_face_ps(float2 uv : TEXCOORD0) : SV_Target {
    float image_right = uv.x >= split_u ? 1.0 : 0.0;
    float4 scales = image_right > 0.5 ? scales_right : scales_left;
    float2 offset = stdgen_gaze_offset(yaw_pitch_deg.x, yaw_pitch_deg.y, scales, input_max_deg, image_right);
    float4 base = t_base_skin.Sample(s_linear_clamp, uv);
    float4 iris = t_iris.Sample(s_linear_clamp, stdgen_iris_uv(uv, offset));
    float mask = t_eye_mask.Sample(s_linear_clamp, uv).r;
    float4 over = t_brow_lash.Sample(s_linear_clamp, uv);
    float3 color = lerp(base.rgb, iris.rgb, iris.a * mask);
    color = lerp(color, over.rgb, over.a);
    return float4(color, base.a);
}
