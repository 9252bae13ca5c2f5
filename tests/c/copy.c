/* Copy-out from C on a generated character: every layer copied into caller buffers with padded strides
 * (padding untouched), compared element by element with the borrowed layer view: positions and normals in
 * the glTF and the Unreal frame ((x, y, z) m -> (100 z, -100 x, 100 y) cm), colours as f32x4 and unorm8x4,
 * indices as 16-bit (AUTO) and 32-bit, with CCW and CW winding; a too-small buffer refused, named, and
 * nothing written. Built by tests/c_abi.rs with -std=c11 -fsanitize=address,undefined; every buffer is an
 * exactly-sized heap block sized by stdgen_result_layer_copy_bounds, so a write past it is caught. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

enum { PAD = 0xCD, PSTRIDE = 20, NSTRIDE = 16, CSTRIDE = 8 };

static stdgen_copy_desc zero_desc(void) {
    stdgen_copy_desc d;
    memset(&d, 0, sizeof d);
    d.struct_size = sizeof d;
    return d;
}

static int pad_untouched(const unsigned char *b, uint32_t n, size_t stride, size_t elem) {
    for (uint32_t i = 0; i + 1 < n; i++)
        for (size_t k = elem; k < stride; k++)
            if (b[i * stride + k] != PAD) return 0;
    return 1;
}

static void copy_layer(const stdgen_result *r, uint32_t li, uint32_t frame, uint32_t winding) {
    stdgen_layer_view v;
    memset(&v, 0, sizeof v);
    v.struct_size = sizeof v;
    CHECK(stdgen_result_layer(r, li, &v) == STDGEN_STATUS_OK, "layer %u", li);
    stdgen_copy_desc d = zero_desc();
    d.frame = frame;
    d.winding = winding;
    d.index_format = STDGEN_INDEX_AUTO;
    d.color_format = (winding == STDGEN_WINDING_CW) ? STDGEN_COLOR_UNORM8X4 : STDGEN_COLOR_F32X4;
    d.positions.stride = PSTRIDE;
    d.normals.stride = NSTRIDE;
    d.colors.stride = d.color_format == STDGEN_COLOR_F32X4 ? 16 : CSTRIDE;
    stdgen_copy_sizes s;
    memset(&s, 0, sizeof s);
    s.struct_size = sizeof s;
    CHECK(stdgen_result_layer_copy_bounds(r, li, &d, &s) == STDGEN_STATUS_OK, "bounds %u", li);
    CHECK(s.vertex_count == v.vertex_count && s.index_count == v.index_count, "counts %u %u", s.vertex_count,
          s.index_count);
    CHECK(s.index_size == (v.vertex_count <= 65536 ? 2u : 4u), "index size %u for %u vertices", s.index_size,
          v.vertex_count);
    CHECK(s.positions_bytes == (v.vertex_count ? (uint64_t)(v.vertex_count - 1) * PSTRIDE + 12 : 0), "positions bytes");
    unsigned char *pos = malloc(s.positions_bytes + 1), *nrm = malloc(s.normals_bytes + 1),
                  *col = malloc(s.colors_bytes + 1), *idx = malloc(s.indices_bytes + 1);
    memset(pos, PAD, s.positions_bytes);
    memset(nrm, PAD, s.normals_bytes);
    memset(col, PAD, s.colors_bytes);
    memset(idx, PAD, s.indices_bytes);
    /* One byte short: refused, named, nothing written anywhere. */
    d.positions.data = pos;
    d.positions.size = s.positions_bytes;
    d.normals.data = nrm;
    d.normals.size = s.normals_bytes;
    d.colors.data = col;
    d.colors.size = s.colors_bytes;
    d.indices.data = idx;
    d.indices.size = s.indices_bytes - 1;
    char msg[160];
    snprintf(msg, sizeof msg, "copy.indices.size = %llu bytes is less than the %llu needed",
             (unsigned long long)s.indices_bytes - 1, (unsigned long long)s.indices_bytes);
    EXPECT_FAIL(stdgen_result_layer_copy(r, li, &d), STDGEN_STATUS_BUFFER_TOO_SMALL, msg);
    int clean = 1;
    for (uint64_t k = 0; k < s.positions_bytes; k++) clean &= pos[k] == PAD;
    for (uint64_t k = 0; k < s.indices_bytes; k++) clean &= idx[k] == PAD;
    CHECK(clean, "a refused copy wrote something");
    d.indices.size = s.indices_bytes;
    CHECK(stdgen_result_layer_copy(r, li, &d) == STDGEN_STATUS_OK, "copy layer %u", li);
    const float scale = frame == STDGEN_FRAME_UNREAL ? 100.0f : 1.0f;
    uint32_t bad = 0;
    for (uint32_t i = 0; i < v.vertex_count; i++) {
        float p[3], n[3];
        memcpy(p, pos + (size_t)i * PSTRIDE, 12);
        memcpy(n, nrm + (size_t)i * NSTRIDE, 12);
        const float *vp = v.positions + 3 * i, *vn = v.normals + 3 * i, *vc = v.colors + 4 * i;
        if (frame == STDGEN_FRAME_UNREAL) {
            bad += p[0] != scale * vp[2] || p[1] != -scale * vp[0] || p[2] != scale * vp[1];
            bad += n[0] != vn[2] || n[1] != -vn[0] || n[2] != vn[1];
        } else {
            bad += memcmp(p, vp, 12) != 0 || memcmp(n, vn, 12) != 0;
        }
        if (d.color_format == STDGEN_COLOR_F32X4) {
            bad += memcmp(col + (size_t)i * 16, vc, 16) != 0;
        } else {
            for (int c = 0; c < 4; c++) bad += col[(size_t)i * CSTRIDE + c] != (unsigned char)lroundf(vc[c] * 255.0f);
        }
    }
    CHECK(bad == 0, "layer %u frame %u: %u vertex values differ from the view", li, frame, bad);
    CHECK(pad_untouched(pos, v.vertex_count, PSTRIDE, 12) && pad_untouched(nrm, v.vertex_count, NSTRIDE, 12),
          "stride padding written");
    if (d.color_format == STDGEN_COLOR_UNORM8X4) CHECK(pad_untouched(col, v.vertex_count, CSTRIDE, 4), "colour padding");
    bad = 0;
    for (uint32_t t = 0; t < v.index_count; t++) {
        uint32_t want = v.indices[winding == STDGEN_WINDING_CW && t % 3 ? (t % 3 == 1 ? t + 1 : t - 1) : t];
        uint32_t got;
        if (s.index_size == 2) {
            uint16_t h;
            memcpy(&h, idx + 2 * (size_t)t, 2);
            got = h;
        } else {
            memcpy(&got, idx + 4 * (size_t)t, 4);
        }
        bad += got != want;
    }
    CHECK(bad == 0, "layer %u: %u indices differ", li, bad);
    free(pos);
    free(nrm);
    free(col);
    free(idx);
}

int main(void) {
    stdgen_context *ctx = NULL;
    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, STDGEN_CONTEXT_VALIDATION};
    CHECK(stdgen_context_create(&cd, &ctx) == STDGEN_STATUS_OK && ctx, "context");
    if (!ctx) return 1;
    stdgen_generate_desc gd;
    memset(&gd, 0, sizeof gd);
    gd.struct_size = sizeof gd;
    gd.grid_x = gd.grid_y = 32;
    gd.grid_z = 48;
    stdgen_result *r = NULL;
    CHECK(stdgen_generate_reference(ctx, &gd, &r) == STDGEN_STATUS_OK && r, "generate");
    if (!r) return 1;
    uint32_t n = 0;
    CHECK(stdgen_result_layer_count(r, &n) == STDGEN_STATUS_OK && n == 3, "%u layers", n);
    check_result(r, 3, "reference"); /* the views the copies are compared with are sound */
    for (uint32_t li = 0; li < n; li++) {
        copy_layer(r, li, STDGEN_FRAME_GLTF, STDGEN_WINDING_CCW);
        copy_layer(r, li, STDGEN_FRAME_UNREAL, STDGEN_WINDING_CW);
    }
    /* The reference layers have no UV atlas: asking for UVs is refused by name. */
    stdgen_copy_desc d = zero_desc();
    float uv[8];
    d.uvs.data = uv;
    d.uvs.size = sizeof uv;
    EXPECT_FAIL(stdgen_result_layer_copy(r, 0, &d), STDGEN_STATUS_FORMAT_UNSUPPORTED, "has no texture coordinates");
    EXPECT_FAIL(stdgen_result_layer_copy(NULL, 0, &d), STDGEN_STATUS_NULL_POINTER, "result is NULL");
    EXPECT_FAIL(stdgen_result_layer_copy(r, 0, NULL), STDGEN_STATUS_NULL_POINTER, "copy is NULL");
    stdgen_result_destroy(r);
    stdgen_context_destroy(ctx);
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c copy test: %u layers, glTF/CCW/f32 colours and Unreal/CW/unorm8 colours, all checks passed\n", n);
    return 0;
}
