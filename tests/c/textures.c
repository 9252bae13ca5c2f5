/* The engine-ready layers from C: generation options in the descriptor, the grown layer view, texture
 * views and the UV / tangent copy-out, on the generated reference character.
 *  - A descriptor of the first ABI 2 size (STDGEN_GENERATE_DESC_SIZE_V2 bytes, in an exactly-sized heap
 *    block) gives the same meshes as a zeroed full-size one: today's defaults, no UVs, no textures.
 *  - triangles[body] = 500 gives 250..500 body triangles; hair's STDGEN_TRIANGLES_GAME with
 *    STDGEN_GENERATE_KEEP_ISLANDS keeps at least the cleaned-up full hair.
 *  - Absurd values (texture size 3 and 5000, a negative island threshold, a triangle budget of 2) are
 *    refused by name and nothing is generated.
 *  - With texture_size = 256: every layer has UVs, tangents (unit xyz, w = +-1), a weld array (welded
 *    vertices share their position) and two textures whose views (256 x 256, row stride 1024, RGBA8, sRGB base
 *    colour / linear normal map, alpha 255) are read to their last byte; a normal map's texels point out of
 *    the surface (z > 0) almost everywhere; an out-of-range texture index is refused by name.
 *  - UVs copied as f32 (stride 12) equal the view; as f16 within 2^-11; tangents copied in the Unreal
 *    frame are (z, -x, y, -w) of the view's.
 * argv[1]: where to write the first texture's texels (raw RGBA8), argv[2]: where to save the GLB;
 * tests/c_abi.rs compares the two. Built with -std=c11 -fsanitize=address,undefined. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

enum { GRID_XY = 32, GRID_Z = 48, TEX = 256 };

static stdgen_generate_desc base_desc(void) {
    stdgen_generate_desc d;
    memset(&d, 0, sizeof d);
    d.struct_size = sizeof d;
    d.grid_x = d.grid_y = GRID_XY;
    d.grid_z = GRID_Z;
    d.layers = STDGEN_LAYER_BODY | STDGEN_LAYER_HAIR;
    return d;
}

static stdgen_layer_view view_of(const stdgen_result *r, uint32_t i) {
    stdgen_layer_view v;
    memset(&v, 0, sizeof v);
    v.struct_size = sizeof v;
    CHECK(stdgen_result_layer(r, i, &v) == STDGEN_STATUS_OK, "layer %u", i);
    return v;
}

/* Old-size descriptor = today's defaults, bit for bit. */
static void old_size_descriptor(stdgen_context *ctx) {
    stdgen_generate_desc full = base_desc();
    stdgen_generate_desc *old = malloc(STDGEN_GENERATE_DESC_SIZE_V2);
    memcpy(old, &full, STDGEN_GENERATE_DESC_SIZE_V2);
    old->struct_size = STDGEN_GENERATE_DESC_SIZE_V2;
    stdgen_result *a = NULL, *b = NULL;
    CHECK(stdgen_generate_reference(ctx, old, &a) == STDGEN_STATUS_OK && a, "old-size desc");
    CHECK(stdgen_generate_reference(ctx, &full, &b) == STDGEN_STATUS_OK && b, "zeroed full-size desc");
    free(old);
    if (!a || !b) return;
    uint32_t na = 0, nb = 0, nt = 99;
    stdgen_result_layer_count(a, &na);
    stdgen_result_layer_count(b, &nb);
    CHECK(na == 2 && nb == 2, "%u / %u layers", na, nb);
    CHECK(stdgen_result_texture_count(a, &nt) == STDGEN_STATUS_OK && nt == 0, "%u textures", nt);
    for (uint32_t i = 0; i < na && i < nb; i++) {
        stdgen_layer_view va = view_of(a, i), vb = view_of(b, i);
        CHECK(va.vertex_count == vb.vertex_count && va.index_count == vb.index_count && va.vertex_count > 0,
              "layer %u: %u/%u vertices", i, va.vertex_count, vb.vertex_count);
        if (va.vertex_count == vb.vertex_count && va.index_count == vb.index_count) {
            CHECK(memcmp(va.positions, vb.positions, 12 * (size_t)va.vertex_count) == 0 &&
                      memcmp(va.indices, vb.indices, 4 * (size_t)va.index_count) == 0,
                  "layer %u: old-size and zeroed descriptors give different meshes", i);
        }
        CHECK(!va.has_uvs && !va.has_textures && !va.uvs && !va.tangents && !va.weld, "layer %u: no atlas", i);
        CHECK(va.base_color_texture == STDGEN_NO_TEXTURE && va.normal_texture == STDGEN_NO_TEXTURE,
              "layer %u: texture indices %u %u", i, va.base_color_texture, va.normal_texture);
    }
    check_result(a, 2, "old-size desc");
    /* Budgets: body to 500 triangles, hair's game budget (above its full count at this grid: kept whole);
     * keeping every island gives at least the cleaned-up vertex count. */
    stdgen_generate_desc bd = base_desc();
    bd.triangles[2] = 500;
    bd.triangles[4] = STDGEN_TRIANGLES_GAME;
    bd.flags = STDGEN_GENERATE_KEEP_ISLANDS;
    stdgen_result *c = NULL;
    CHECK(stdgen_generate_reference(ctx, &bd, &c) == STDGEN_STATUS_OK && c, "budgeted desc");
    if (c) {
        stdgen_layer_view body = view_of(c, 0), hair = view_of(c, 1), body0 = view_of(a, 0), hair0 = view_of(a, 1);
        CHECK(body.index_count / 3 <= 500 && body.index_count / 3 >= 250 && body0.index_count / 3 > 500,
              "body: %u triangles for a budget of 500 (full: %u)", body.index_count / 3, body0.index_count / 3);
        CHECK(hair.index_count >= hair0.index_count && hair.vertex_count >= hair0.vertex_count,
              "hair with its game budget and every island: %u triangles, cleaned full mesh %u", hair.index_count / 3,
              hair0.index_count / 3);
        stdgen_result_destroy(c);
    }
    stdgen_result_destroy(a);
    stdgen_result_destroy(b);
}

static void absurd_values(stdgen_context *ctx) {
    struct {
        int field;
        float value;
        const char *needle;
    } cases[] = {
        {0, 3, "texture size 3 is out of range (16..=4096 texels)"},
        {0, 5000, "texture size 5000 is out of range"},
        {1, -0.5f, "desc.min_island_voxels = -0.5 must be a finite number >= 0"},
        {2, 2, "desc.triangles[2] (body) = 2 is too small"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        stdgen_generate_desc d = base_desc();
        if (cases[i].field == 0) d.texture_size = (uint32_t)cases[i].value;
        if (cases[i].field == 1) d.min_island_voxels = cases[i].value;
        if (cases[i].field == 2) d.triangles[2] = (uint32_t)cases[i].value;
        stdgen_result *r = NULL;
        EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, cases[i].needle);
        CHECK(r == NULL, "case %zu: a result was written", i);
    }
}

static float half_to_float(uint16_t h) {
    uint32_t e = (h >> 10) & 31, m = h & 1023;
    float v = e == 0 ? ldexpf((float)m, -24) : ldexpf((float)(m | 1024), (int)e - 25);
    return (h & 0x8000) ? -v : v;
}

static void copies(const stdgen_result *r, uint32_t li, const stdgen_layer_view *v) {
    stdgen_copy_desc d;
    memset(&d, 0, sizeof d);
    d.struct_size = sizeof d;
    d.uvs.stride = 12;
    d.tangents.stride = 16;
    d.frame = STDGEN_FRAME_UNREAL;
    stdgen_copy_sizes s;
    memset(&s, 0, sizeof s);
    s.struct_size = sizeof s;
    CHECK(stdgen_result_layer_copy_bounds(r, li, &d, &s) == STDGEN_STATUS_OK, "bounds");
    CHECK(s.has_uvs == 1 && s.has_tangents == 1, "layer %u: has_uvs %u has_tangents %u", li, s.has_uvs,
          s.has_tangents);
    CHECK(s.uvs_bytes == (uint64_t)(v->vertex_count - 1) * 12 + 8 && s.tangents_bytes == 16ull * v->vertex_count,
          "sizes %llu %llu", (unsigned long long)s.uvs_bytes, (unsigned long long)s.tangents_bytes);
    unsigned char *uv = malloc(s.uvs_bytes), *tg = malloc(s.tangents_bytes);
    d.uvs.data = uv;
    d.uvs.size = s.uvs_bytes;
    d.tangents.data = tg;
    d.tangents.size = s.tangents_bytes;
    CHECK(stdgen_result_layer_copy(r, li, &d) == STDGEN_STATUS_OK, "copy uvs + tangents");
    uint32_t bad = 0;
    for (uint32_t i = 0; i < v->vertex_count; i++) {
        bad += memcmp(uv + 12 * (size_t)i, v->uvs + 2 * i, 8) != 0;
        float t[4];
        memcpy(t, tg + 16 * (size_t)i, 16);
        const float *w = v->tangents + 4 * i;
        bad += t[0] != w[2] || t[1] != -w[0] || t[2] != w[1] || t[3] != -w[3];
    }
    CHECK(bad == 0, "layer %u: %u copied UVs / Unreal tangents differ from the view", li, bad);
    /* Half-float UVs: within half's precision on [0, 1]. */
    d.uv_format = STDGEN_UV_F16X2;
    d.uvs.stride = 0;
    d.tangents.data = NULL;
    CHECK(stdgen_result_layer_copy(r, li, &d) == STDGEN_STATUS_OK, "copy f16 uvs");
    bad = 0;
    for (uint32_t i = 0; i < v->vertex_count; i++) {
        uint16_t h[2];
        memcpy(h, uv + 4 * (size_t)i, 4);
        for (int k = 0; k < 2; k++) bad += fabsf(half_to_float(h[k]) - v->uvs[2 * i + k]) > 1.0f / 2048.0f;
    }
    CHECK(bad == 0, "layer %u: %u half UVs off", li, bad);
    free(uv);
    free(tg);
}

static void textured(stdgen_context *ctx, const char *raw_path, const char *glb_path) {
    stdgen_generate_desc d = base_desc();
    d.texture_size = TEX;
    stdgen_result *r = NULL;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_OK && r, "textured generation");
    if (!r) return;
    uint32_t nl = 0, nt = 0;
    stdgen_result_layer_count(r, &nl);
    /* Base colour and normal map per layer, then the iris, brow/lash and eye-mask textures when the face was found. */
    stdgen_gaze_view g;
    memset(&g, 0, sizeof g);
    g.struct_size = sizeof g;
    CHECK(stdgen_result_gaze(r, &g) == STDGEN_STATUS_OK, "gaze view");
    CHECK(stdgen_result_texture_count(r, &nt) == STDGEN_STATUS_OK && nt == 2 * nl + (g.available ? 3u : 0u),
          "%u textures, %u layers, gaze available %u (%s)", nt, nl, g.available, g.reason ? g.reason : "");
    check_result(r, 2, "textured");
    for (uint32_t li = 0; li < nl; li++) {
        stdgen_layer_view v = view_of(r, li);
        CHECK(v.has_uvs && v.has_textures && v.uvs && v.tangents && v.weld, "layer %u: atlas and textures", li);
        if (!v.tangents || !v.weld || !v.uvs) continue;
        uint32_t bad = 0;
        for (uint32_t i = 0; i < v.vertex_count; i++) {
            const float *t = v.tangents + 4 * i;
            float len = sqrtf(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
            bad += fabsf(len - 1.0f) > 1e-3f || (t[3] != 1.0f && t[3] != -1.0f);
            bad += !(v.uvs[2 * i] >= 0.0f && v.uvs[2 * i] <= 1.0f && v.uvs[2 * i + 1] >= 0.0f && v.uvs[2 * i + 1] <= 1.0f);
            uint32_t w = v.weld[i];
            /* The first vertex split from welded vertex w is at or before i and has i's position. */
            bad += w >= v.vertex_count;
        }
        CHECK(bad == 0, "layer %u: %u bad tangents / UVs / weld entries", li, bad);
        /* Vertices with one weld value share their position. */
        uint32_t *first = malloc(sizeof(uint32_t) * v.vertex_count);
        for (uint32_t i = 0; i < v.vertex_count; i++) first[i] = UINT32_MAX;
        uint32_t seams = 0;
        bad = 0;
        for (uint32_t i = 0; i < v.vertex_count; i++) {
            uint32_t w = v.weld[i];
            if (w >= v.vertex_count) continue;
            if (first[w] == UINT32_MAX) {
                first[w] = i;
            } else {
                seams++;
                bad += memcmp(v.positions + 3 * first[w], v.positions + 3 * i, 12) != 0;
            }
        }
        free(first);
        CHECK(bad == 0 && seams > 0, "layer %u: %u of %u seam duplicates moved", li, bad, seams);
        uint32_t idx[2] = {v.base_color_texture, v.normal_texture};
        for (int k = 0; k < 2; k++) {
            stdgen_texture_view t;
            memset(&t, 0, sizeof t);
            t.struct_size = sizeof t;
            CHECK(idx[k] < nt && stdgen_result_texture(r, idx[k], &t) == STDGEN_STATUS_OK, "texture %u", idx[k]);
            CHECK(t.struct_size == sizeof t && t.width == TEX && t.height == TEX && t.row_stride == 4 * TEX &&
                      t.format == STDGEN_TEXTURE_FORMAT_RGBA8 && t.layer == li,
                  "texture %u: %ux%u stride %u format %u layer %u", idx[k], t.width, t.height, t.row_stride,
                  t.format, t.layer);
            CHECK(t.kind == (k ? STDGEN_TEXTURE_NORMAL : STDGEN_TEXTURE_BASE_COLOR) &&
                      t.color_space == (k ? STDGEN_COLOR_SPACE_LINEAR : STDGEN_COLOR_SPACE_SRGB),
                  "texture %u: kind %u colour space %u", idx[k], t.kind, t.color_space);
            if (!t.pixels || t.row_stride != 4 * TEX) continue;
            uint32_t opaque = 0, outward = 0;
            for (uint32_t y = 0; y < t.height; y++)
                for (uint32_t x = 0; x < t.width; x++) {
                    const unsigned char *p = t.pixels + (size_t)y * t.row_stride + 4 * x;
                    opaque += p[3] == 255;
                    outward += p[2] > 128;
                }
            CHECK(opaque == TEX * TEX, "texture %u: %u of %u texels opaque", idx[k], opaque, TEX * TEX);
            if (k) CHECK(outward >= TEX * TEX * 9 / 10, "normal map %u: only %u texels with z > 0", idx[k], outward);
            if (idx[k] == 0) {
                FILE *f = fopen(raw_path, "wb");
                CHECK(f && fwrite(t.pixels, 1, (size_t)t.height * t.row_stride, f) == (size_t)t.height * t.row_stride,
                      "writing %s", raw_path);
                if (f) fclose(f);
            }
        }
        copies(r, li, &v);
    }
    stdgen_texture_view t;
    memset(&t, 0, sizeof t);
    t.struct_size = sizeof t;
    char msg[96];
    snprintf(msg, sizeof msg, "texture index %u out of range (the result has %u textures)", nt, nt);
    EXPECT_FAIL(stdgen_result_texture(r, nt, &t), STDGEN_STATUS_INVALID_ARGUMENT, msg);
    CHECK(t.width == 0 && t.pixels == NULL, "a refused call wrote the view");
    CHECK(stdgen_result_save_glb(r, glb_path) == STDGEN_STATUS_OK, "save %s", glb_path);
    stdgen_result_destroy(r);
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: textures RAW_OUT GLB_OUT\n");
        return 2;
    }
    stdgen_context *ctx = NULL;
    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, STDGEN_CONTEXT_VALIDATION};
    CHECK(stdgen_context_create(&cd, &ctx) == STDGEN_STATUS_OK && ctx, "context");
    if (!ctx) return 1;
    old_size_descriptor(ctx);
    absurd_values(ctx);
    textured(ctx, argv[1], argv[2]);
    stdgen_context_destroy(ctx);
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c textures test: old-size desc = defaults, absurd values refused, %dx%d textures, UVs and tangents copied, all checks passed\n",
           TEX, TEX);
    return 0;
}
