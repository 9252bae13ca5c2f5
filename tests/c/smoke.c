/* The whole C ABI path in one file: context, generation, layer views, GLB, errors, cancellation.
 * Built by tests/c_abi.rs with -std=c99 -Wall -Wextra -Werror -fsanitize=address,undefined. */
#include "stdgen.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures = 0;

#define CHECK(cond, ...)                                                                                      \
    do {                                                                                                      \
        if (!(cond)) {                                                                                        \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                                  \
            fprintf(stderr, __VA_ARGS__);                                                                     \
            fprintf(stderr, " (last error: %s)\n", stdgen_last_error_message());                              \
            failures++;                                                                                       \
        }                                                                                                     \
    } while (0)

static void on_log(void *user, uint32_t level, const char *msg) {
    (void)user;
    if (level <= STDGEN_LOG_WARN) fprintf(stderr, "stdgen log %u: %s\n", level, msg);
}

static int cancel_at_field(void *user, uint32_t stage, float fraction) {
    int *calls = (int *)user;
    (*calls)++;
    (void)fraction;
    return stage >= 2; /* stop once fine field evaluation starts */
}

static stdgen_generate_desc small_desc(void) {
    stdgen_generate_desc d;
    memset(&d, 0, sizeof d);
    d.struct_size = sizeof d;
    d.grid_x = 64;
    d.grid_y = 64;
    d.grid_z = 96;
    return d;
}

static int cancel_in_network(void *user, uint32_t stage, float fraction) {
    (void)user;
    (void)fraction;
    return stage == 5;
}

/* The model path: load errors, view validation, generation from host pixels, cancellation. */
static void model_checks(stdgen_context *ctx, const char *weights, const char *not_weights) {
    stdgen_model *m = NULL;
    stdgen_model_desc md;
    memset(&md, 0, sizeof md);
    md.struct_size = sizeof md;
    CHECK(stdgen_model_load(ctx, &md, &m) == STDGEN_STATUS_NULL_POINTER && m == NULL, "NULL model path");
    md.path = "/nonexistent/model.safetensors";
    CHECK(stdgen_model_load(ctx, &md, &m) == STDGEN_STATUS_IO && m == NULL, "missing model file");
    CHECK(strstr(stdgen_last_error_message(), "/nonexistent/model.safetensors") != NULL, "names the path: %s",
          stdgen_last_error_message());
    md.path = not_weights;
    CHECK(stdgen_model_load(ctx, &md, &m) == STDGEN_STATUS_FORMAT && m == NULL, "not a safetensors file");
    md.path = weights;
    CHECK(stdgen_model_load(ctx, &md, &m) == STDGEN_STATUS_OK && m != NULL, "model load");
    if (!m) return;

    /* Six RGBA views of 50x40 pixels with a padded stride: any size is resized to the model's input. */
    enum { W = 50, H = 40, STRIDE = W * 4 + 8 };
    static uint8_t pixels[6][H * STRIDE];
    stdgen_image views[6];
    for (int v = 0; v < 6; v++) {
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                uint8_t *p = &pixels[v][y * STRIDE + x * 4];
                p[0] = (uint8_t)(x * 5 + v * 20);
                p[1] = (uint8_t)(y * 6);
                p[2] = (uint8_t)(128 + v);
                p[3] = (uint8_t)((x + y) % 2 ? 255 : 128);
            }
        views[v].pixels = pixels[v];
        views[v].width = W;
        views[v].height = H;
        views[v].row_stride = STRIDE;
        views[v].format = STDGEN_PIXEL_RGBA8;
    }
    stdgen_generate_desc d = small_desc();
    d.grid_x = d.grid_y = 16;
    d.grid_z = 24;
    d.layers = STDGEN_LAYER_WHOLE | STDGEN_LAYER_BODY;
    stdgen_result *r = NULL;
    CHECK(stdgen_generate_from_images(ctx, m, views, 5, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "5 views");
    CHECK(stdgen_generate_from_images(ctx, NULL, views, 6, &d, &r) == STDGEN_STATUS_NULL_POINTER, "NULL model");
    views[2].format = 9;
    CHECK(stdgen_generate_from_images(ctx, m, views, 6, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "bad format");
    CHECK(strstr(stdgen_last_error_message(), "views[2].format = 9") != NULL, "names the view: %s",
          stdgen_last_error_message());
    views[2].format = STDGEN_PIXEL_RGBA8;
    views[3].row_stride = 10;
    CHECK(stdgen_generate_from_images(ctx, m, views, 6, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "bad stride");
    views[3].row_stride = STRIDE;
    views[4].width = 0;
    CHECK(stdgen_generate_from_images(ctx, m, views, 6, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "zero width");
    views[4].width = W;
    d.progress = cancel_in_network;
    CHECK(stdgen_generate_from_images(ctx, m, views, 6, &d, &r) == STDGEN_STATUS_CANCELLED && r == NULL, "cancel in network");
    d.progress = NULL;
    CHECK(stdgen_generate_from_images(ctx, m, views, 6, &d, &r) == STDGEN_STATUS_OK && r != NULL, "generate from images");
    if (r) {
        uint32_t n = 0;
        CHECK(stdgen_result_layer_count(r, &n) == STDGEN_STATUS_OK && n == 2, "two layers, got %u", n);
        stdgen_layer_view v;
        memset(&v, 0, sizeof v);
        v.struct_size = sizeof v;
        CHECK(stdgen_result_layer(r, 0, &v) == STDGEN_STATUS_OK && strcmp(v.name, "whole") == 0, "whole layer");
        stdgen_result_destroy(r);
    }
    stdgen_model_destroy(m);
    stdgen_model_destroy(NULL);
}


int main(int argc, char **argv) {
    const char *glb_path = argc > 1 ? argv[1] : "smoke.glb";
    CHECK(stdgen_abi_version() == STDGEN_ABI_VERSION, "abi %u", stdgen_abi_version());
    CHECK(stdgen_version() == ((STDGEN_VERSION_MAJOR << 22) | (STDGEN_VERSION_MINOR << 12) | STDGEN_VERSION_PATCH),
          "version %u", stdgen_version());
    CHECK(strcmp(stdgen_status_string(STDGEN_STATUS_CANCELLED), "STDGEN_STATUS_CANCELLED") == 0, "status string");
    CHECK(stdgen_set_log_callback(on_log, NULL, STDGEN_LOG_WARN) == STDGEN_STATUS_OK, "log callback");
    CHECK(stdgen_set_log_callback(on_log, NULL, 99) == STDGEN_STATUS_INVALID_ARGUMENT, "bad log level");

    uint32_t n_devices = 0;
    CHECK(stdgen_device_list(NULL, 0, &n_devices) == STDGEN_STATUS_OK && n_devices > 0, "devices %u", n_devices);
    stdgen_device_info info[4];
    uint32_t listed = 0;
    CHECK(stdgen_device_list(info, 4, &listed) == STDGEN_STATUS_OK && listed == n_devices, "device list");
    CHECK(stdgen_device_list(NULL, 4, &listed) == STDGEN_STATUS_NULL_POINTER, "device list NULL out");

    /* Context: NULLs, wrong ABI, too-small descriptor. */
    stdgen_context *ctx = NULL;
    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, STDGEN_CONTEXT_VALIDATION};
    CHECK(stdgen_context_create(NULL, &ctx) == STDGEN_STATUS_NULL_POINTER && ctx == NULL, "NULL desc");
    CHECK(stdgen_context_create(&cd, NULL) == STDGEN_STATUS_NULL_POINTER, "NULL out");
    stdgen_context_desc bad = cd;
    bad.abi_version = STDGEN_ABI_VERSION + 1;
    CHECK(stdgen_context_create(&bad, &ctx) == STDGEN_STATUS_ABI_MISMATCH && ctx == NULL, "ABI mismatch");
    CHECK(strstr(stdgen_last_error_message(), "ABI version 2") != NULL, "message names the version: %s",
          stdgen_last_error_message());
    bad = cd;
    bad.struct_size = 4;
    CHECK(stdgen_context_create(&bad, &ctx) == STDGEN_STATUS_STRUCT_SIZE && ctx == NULL, "struct size");
    bad = cd;
    bad.device_index = 1000;
    CHECK(stdgen_context_create(&bad, &ctx) == STDGEN_STATUS_NO_DEVICE && ctx == NULL, "no device 1000");
    CHECK(stdgen_context_create(&cd, &ctx) == STDGEN_STATUS_OK && ctx != NULL, "context");
    if (!ctx) return 1;

    /* Bad generation requests: each a named status, nothing written. */
    stdgen_result *r = NULL;
    stdgen_generate_desc d = small_desc();
    CHECK(stdgen_generate_reference(NULL, &d, &r) == STDGEN_STATUS_NULL_POINTER && r == NULL, "NULL ctx");
    CHECK(stdgen_generate_reference(ctx, NULL, &r) == STDGEN_STATUS_NULL_POINTER && r == NULL, "NULL desc");
    CHECK(stdgen_generate_reference(ctx, &d, NULL) == STDGEN_STATUS_NULL_POINTER, "NULL out");
    d.grid_x = 0;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "zero grid");
    CHECK(strstr(stdgen_last_error_message(), "x = 0") != NULL, "names x = 0: %s", stdgen_last_error_message());
    d = small_desc();
    d.grid_z = (uint32_t)-5;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "negative grid");
    CHECK(strstr(stdgen_last_error_message(), "4294967291") != NULL, "names the value: %s", stdgen_last_error_message());
    d = small_desc();
    d.grid_x = d.grid_y = d.grid_z = 100000;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "absurd grid");
    d = small_desc();
    d.layers = 1u << 7;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_INVALID_ARGUMENT && r == NULL, "unknown layer bit");
    d = small_desc();
    d.memory_budget = 1024;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_OVER_BUDGET && r == NULL, "over budget");
    d = small_desc();
    d.flags = STDGEN_GENERATE_DENSE;
    d.grid_x = d.grid_y = 1024;
    d.grid_z = 1536;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_OVER_BUDGET && r == NULL, "dense over budget");
    d = small_desc();
    d.struct_size = 8;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_STRUCT_SIZE && r == NULL, "small desc");

    /* Cancellation from the progress callback. */
    int calls = 0;
    d = small_desc();
    d.progress = cancel_at_field;
    d.progress_user_data = &calls;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_CANCELLED && r == NULL, "cancel");
    CHECK(calls > 0, "progress called");

    /* The real path. */
    d = small_desc();
    d.layers = STDGEN_LAYER_BODY | STDGEN_LAYER_CLOTH | STDGEN_LAYER_HAIR;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_OK && r != NULL, "generate");
    if (r) {
        uint32_t n = 0;
        CHECK(stdgen_result_layer_count(r, &n) == STDGEN_STATUS_OK && n == 3, "layer count %u", n);
        const char *names[3] = {"body", "cloth", "hair"};
        for (uint32_t i = 0; i < n && i < 3; i++) {
            stdgen_layer_view v;
            memset(&v, 0, sizeof v);
            v.struct_size = sizeof v;
            CHECK(stdgen_result_layer(r, i, &v) == STDGEN_STATUS_OK, "layer %u", i);
            CHECK(strcmp(v.name, names[i]) == 0, "layer %u is %s", i, v.name);
            CHECK(v.vertex_count > 100 && v.index_count % 3 == 0 && v.index_count > 0, "layer %s sizes %u %u", v.name,
                  v.vertex_count, v.index_count);
            for (uint32_t k = 0; k < v.index_count; k++) {
                if (v.indices[k] >= v.vertex_count) {
                    CHECK(0, "index %u out of range", v.indices[k]);
                    break;
                }
            }
            for (uint32_t k = 0; k < v.vertex_count; k++) {
                for (int a = 0; a < 3; a++) {
                    float p = v.positions[3 * k + a];
                    if (p < v.bounds_min[a] || p > v.bounds_max[a]) {
                        CHECK(0, "vertex outside bounds");
                        k = v.vertex_count;
                        break;
                    }
                }
            }
            /* Output frame: +Y up, so the body spans more in y than in x or z. */
            if (i == 0)
                CHECK(v.bounds_max[1] - v.bounds_min[1] > v.bounds_max[0] - v.bounds_min[0], "body is upright");
        }
        stdgen_layer_view v;
        memset(&v, 0, sizeof v);
        v.struct_size = sizeof v;
        CHECK(stdgen_result_layer(r, 7, &v) == STDGEN_STATUS_INVALID_ARGUMENT, "layer index out of range");
        v.struct_size = 4;
        CHECK(stdgen_result_layer(r, 0, &v) == STDGEN_STATUS_STRUCT_SIZE, "view struct size");
        CHECK(stdgen_result_layer(r, 0, NULL) == STDGEN_STATUS_NULL_POINTER, "NULL view");
        CHECK(stdgen_result_save_glb(r, NULL) == STDGEN_STATUS_NULL_POINTER, "NULL path");
        CHECK(stdgen_result_save_glb(r, "/nonexistent-dir/x.glb") == STDGEN_STATUS_IO, "unwritable path");
        CHECK(stdgen_result_save_glb(r, glb_path) == STDGEN_STATUS_OK, "save glb");
        FILE *f = fopen(glb_path, "rb");
        char magic[4] = {0};
        CHECK(f && fread(magic, 1, 4, f) == 4 && memcmp(magic, "glTF", 4) == 0, "GLB magic");
        if (f) fclose(f);
        stdgen_result_destroy(r);
    }
    stdgen_result_destroy(NULL);
    if (argc > 2) model_checks(ctx, argv[2], glb_path);
    stdgen_context_destroy(ctx);
    stdgen_context_destroy(NULL);
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c smoke test: all checks passed\n");
    return 0;
}
