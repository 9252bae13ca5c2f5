/* The whole C ABI path in one file: context, generation, layer views, GLB, errors, cancellation.
 * Built by tests/c_abi.rs with -std=c99 -Wall -Wextra -Werror -fsanitize=address,undefined and run under
 * LeakSanitizer. Every borrowed array the header hands out is read to its last element (check.h), and every
 * failing call is checked for its status and for a message that names the offending value. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

static void on_log(void *user, uint32_t level, const char *msg) {
    (void)user;
    if (level <= STDGEN_LOG_WARN) fprintf(stderr, "stdgen log %u: %s\n", level, msg);
}

static int cancel_at_field(void *user, uint32_t stage, float fraction) {
    int *calls = (int *)user;
    (*calls)++;
    (void)fraction;
    return stage >= STDGEN_STAGE_FIELD; /* stop once fine field evaluation starts */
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
    return stage == STDGEN_STAGE_NETWORK;
}

/* The names in folder `dir` (without "." and ".."), sorted, joined by spaces into `out`. */
static void dir_listing(const char *dir, char *out, size_t cap) {
    char names[16][256];
    int n = 0;
    out[0] = 0;
    DIR *d = opendir(dir);
    CHECK(d != NULL, "opendir %s", dir);
    if (!d) return;
    struct dirent *e;
    while ((e = readdir(d)) != NULL && n < 16) {
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0) continue;
        snprintf(names[n++], 256, "%s", e->d_name);
    }
    closedir(d);
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && strcmp(names[j - 1], names[j]) > 0; j--) {
            char t[256];
            memcpy(t, names[j], 256);
            memcpy(names[j], names[j - 1], 256);
            memcpy(names[j - 1], t, 256);
        }
    for (int i = 0; i < n; i++) {
        if (i) strncat(out, " ", cap - strlen(out) - 1);
        strncat(out, names[i], cap - strlen(out) - 1);
    }
}

/* stdgen_result_save_glb writes nothing on failure: no file, no temporary file left in the folder. */
static void save_glb_checks(const stdgen_result *r, const char *glb_path) {
    char dir[] = "/tmp/stdgen-smoke-glb-XXXXXX";
    CHECK(mkdtemp(dir) != NULL, "mkdtemp");
    char path[1024], listing[4096];
    EXPECT_FAIL(stdgen_result_save_glb(NULL, glb_path), STDGEN_STATUS_NULL_POINTER, "result is NULL");
    EXPECT_FAIL(stdgen_result_save_glb(r, NULL), STDGEN_STATUS_NULL_POINTER, "path is NULL");
    EXPECT_FAIL(stdgen_result_save_glb(r, ""), STDGEN_STATUS_INVALID_ARGUMENT, "path is empty");
    /* A folder that does not exist (the message names the folder; the file it names is the temporary one). */
    char missing[512];
    snprintf(missing, sizeof missing, "%s/missing/", dir);
    snprintf(path, sizeof path, "%sx.glb", missing);
    EXPECT_FAIL(stdgen_result_save_glb(r, path), STDGEN_STATUS_IO, missing);
    dir_listing(dir, listing, sizeof listing);
    CHECK(strcmp(listing, "") == 0, "a failed save left '%s' in %s", listing, dir);
    /* The target is a folder: the write of the temporary file succeeds, the rename fails. */
    snprintf(path, sizeof path, "%s/taken.glb", dir);
    CHECK(mkdir(path, 0700) == 0, "mkdir %s", path);
    EXPECT_FAIL(stdgen_result_save_glb(r, path), STDGEN_STATUS_IO, path);
    dir_listing(dir, listing, sizeof listing);
    CHECK(strcmp(listing, "taken.glb") == 0, "a failed save left '%s' in %s", listing, dir);
    dir_listing(path, listing, sizeof listing);
    CHECK(strcmp(listing, "") == 0, "a failed save wrote '%s' into the folder %s", listing, path);
    CHECK(rmdir(path) == 0, "rmdir %s", path);
    /* Success leaves exactly the file. */
    snprintf(path, sizeof path, "%s/ok.glb", dir);
    CHECK(stdgen_result_save_glb(r, path) == STDGEN_STATUS_OK, "save %s", path);
    dir_listing(dir, listing, sizeof listing);
    CHECK(strcmp(listing, "ok.glb") == 0, "after saving, %s holds '%s'", dir, listing);
    unlink(path);
    rmdir(dir);
    /* And the caller's path. */
    CHECK(stdgen_result_save_glb(r, glb_path) == STDGEN_STATUS_OK, "save glb");
    FILE *f = fopen(glb_path, "rb");
    char magic[4] = {0};
    CHECK(f && fread(magic, 1, 4, f) == 4 && memcmp(magic, "glTF", 4) == 0, "GLB magic");
    if (f) fclose(f);
}

/* The model path: load errors, view validation, generation from host pixels, cancellation. */
static void model_checks(stdgen_context *ctx, const char *weights, const char *not_weights) {
    stdgen_model *m = NULL;
    stdgen_model_desc md;
    memset(&md, 0, sizeof md);
    md.struct_size = sizeof md;
    EXPECT_FAIL(stdgen_model_load(ctx, &md, &m), STDGEN_STATUS_NULL_POINTER, "path is NULL");
    CHECK(m == NULL, "NULL model path wrote *out");
    EXPECT_FAIL(stdgen_model_load(NULL, &md, &m), STDGEN_STATUS_NULL_POINTER, "ctx is NULL");
    md.path = "/nonexistent/model.safetensors";
    EXPECT_FAIL(stdgen_model_load(ctx, &md, &m), STDGEN_STATUS_IO, "/nonexistent/model.safetensors");
    CHECK(m == NULL, "missing model file wrote *out");
    md.path = not_weights;
    EXPECT_FAIL(stdgen_model_load(ctx, &md, &m), STDGEN_STATUS_FORMAT, not_weights);
    CHECK(m == NULL, "not a safetensors file wrote *out");
    md.path = weights;
    md.face_path = "/nonexistent/face.safetensors";
    EXPECT_FAIL(stdgen_model_load(ctx, &md, &m), STDGEN_STATUS_IO, "/nonexistent/face.safetensors");
    md.face_path = NULL;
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
        views[v].struct_size = sizeof views[v];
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
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, views, 5, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "view_count = 5");
    EXPECT_FAIL(stdgen_generate_from_images(ctx, NULL, views, 6, &d, &r), STDGEN_STATUS_NULL_POINTER, "model is NULL");
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, NULL, 6, &d, &r), STDGEN_STATUS_NULL_POINTER, "views is NULL");
    views[2].format = 9;
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, views, 6, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "views[2].format = 9");
    views[2].format = STDGEN_PIXEL_RGBA8;
    views[3].row_stride = 10;
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, views, 6, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT,
                "views[3].row_stride = 10");
    views[3].row_stride = STRIDE;
    views[4].width = 0;
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, views, 6, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "views[4] is 0x40");
    views[4].width = W;
    views[1].pixels = NULL;
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, views, 6, &d, &r), STDGEN_STATUS_NULL_POINTER, "views[1].pixels");
    views[1].pixels = pixels[1];
    CHECK(r == NULL, "a failed generation wrote *out");
    d.progress = cancel_in_network;
    EXPECT_FAIL(stdgen_generate_from_images(ctx, m, views, 6, &d, &r), STDGEN_STATUS_CANCELLED, "cancelled");
    CHECK(r == NULL, "a cancelled generation wrote *out");
    d.progress = NULL;
    CHECK(stdgen_generate_from_images(ctx, m, views, 6, &d, &r) == STDGEN_STATUS_OK && r != NULL, "generate from images");
    if (r) {
        check_result(r, 2, "from images");
        stdgen_layer_view v;
        memset(&v, 0, sizeof v);
        v.struct_size = sizeof v;
        CHECK(stdgen_result_layer(r, 0, &v) == STDGEN_STATUS_OK && strcmp(v.name, "whole") == 0, "whole layer");
        CHECK(stdgen_result_layer(r, 1, &v) == STDGEN_STATUS_OK && strcmp(v.name, "body") == 0, "body layer");
        stdgen_result_destroy(r);
    }
    stdgen_model_destroy(m);
    stdgen_model_destroy(NULL);
}

/* Reads every field of every device entry; also a list into a one-entry heap block (ASan catches a write
 * past `capacity`). */
static void device_checks(void) {
    uint32_t n = 0;
    CHECK(stdgen_device_list(NULL, 0, &n) == STDGEN_STATUS_OK && n > 0, "devices %u", n);
    EXPECT_FAIL(stdgen_device_list(NULL, 4, &n), STDGEN_STATUS_NULL_POINTER, "out (with capacity > 0)");
    EXPECT_FAIL(stdgen_device_list(NULL, 0, NULL), STDGEN_STATUS_NULL_POINTER, "count is NULL");
    if (n == 0) return;
    stdgen_device_info *info = (stdgen_device_info *)malloc(n * sizeof *info);
    info[0].struct_size = sizeof *info;
    uint32_t listed = 0, usable = 0;
    CHECK(stdgen_device_list(info, n, &listed) == STDGEN_STATUS_OK && listed == n, "device list %u of %u", listed, n);
    for (uint32_t i = 0; i < listed && i < n; i++) {
        const stdgen_device_info *d = &info[i];
        CHECK(memchr(d->name, 0, sizeof d->name) != NULL && strlen(d->name) > 0, "device %u: name not a NUL-terminated string", i);
        CHECK(d->index < n, "device %u: index %u", i, d->index);
        CHECK(d->struct_size == sizeof *d, "device %u: struct_size %u", i, d->struct_size);
        CHECK(d->device_type <= STDGEN_DEVICE_TYPE_CPU, "device %u: type %u", i, d->device_type);
        CHECK(d->usable <= 1, "device %u: usable %u", i, d->usable);
        if (d->usable) {
            usable++;
            CHECK(d->subgroup_size > 0 && (d->subgroup_size & (d->subgroup_size - 1)) == 0, "device %u: subgroup %u", i,
                  d->subgroup_size);
            CHECK(d->device_local_bytes > 0 && d->max_storage_buffer_range > 0, "device %u: sizes", i);
        }
    }
    CHECK(usable > 0, "no usable device among %u", n);
    stdgen_device_info *one = (stdgen_device_info *)malloc(sizeof *one);
    one->struct_size = sizeof *one;
    uint32_t count = 0;
    CHECK(stdgen_device_list(one, 1, &count) == STDGEN_STATUS_OK && count == n, "capacity 1: count %u of %u", count, n);
    CHECK(memcmp(one, &info[0], sizeof *one) == 0, "capacity 1: a different first entry");
    free(one);
    free(info);
}

int main(int argc, char **argv) {
    const char *glb_path = argc > 1 ? argv[1] : "smoke.glb";
    CHECK(stdgen_abi_version() == STDGEN_ABI_VERSION, "abi %u", stdgen_abi_version());
    CHECK(stdgen_version() == ((STDGEN_VERSION_MAJOR << 22) | (STDGEN_VERSION_MINOR << 12) | STDGEN_VERSION_PATCH),
          "version %u", stdgen_version());
    /* Every status has its own static name. */
    const stdgen_status codes[] = {STDGEN_STATUS_OK, STDGEN_STATUS_INVALID_ARGUMENT, STDGEN_STATUS_NULL_POINTER,
                                   STDGEN_STATUS_ABI_MISMATCH, STDGEN_STATUS_STRUCT_SIZE, STDGEN_STATUS_OVER_BUDGET,
                                   STDGEN_STATUS_OUT_OF_MEMORY, STDGEN_STATUS_NO_DEVICE, STDGEN_STATUS_DEVICE_ERROR,
                                   STDGEN_STATUS_DEVICE_LOST, STDGEN_STATUS_IO, STDGEN_STATUS_FORMAT,
                                   STDGEN_STATUS_WEIGHT_MISMATCH, STDGEN_STATUS_CANCELLED, STDGEN_STATUS_INTERNAL};
    const char *names[] = {"STDGEN_STATUS_OK", "STDGEN_STATUS_INVALID_ARGUMENT", "STDGEN_STATUS_NULL_POINTER",
                           "STDGEN_STATUS_ABI_MISMATCH", "STDGEN_STATUS_STRUCT_SIZE", "STDGEN_STATUS_OVER_BUDGET",
                           "STDGEN_STATUS_OUT_OF_MEMORY", "STDGEN_STATUS_NO_DEVICE", "STDGEN_STATUS_DEVICE_ERROR",
                           "STDGEN_STATUS_DEVICE_LOST", "STDGEN_STATUS_IO", "STDGEN_STATUS_FORMAT",
                           "STDGEN_STATUS_WEIGHT_MISMATCH", "STDGEN_STATUS_CANCELLED", "STDGEN_STATUS_INTERNAL"};
    for (size_t i = 0; i < sizeof codes / sizeof codes[0]; i++)
        CHECK(strcmp(stdgen_status_string(codes[i]), names[i]) == 0, "status %u is '%s'", codes[i],
              stdgen_status_string(codes[i]));
    CHECK(strcmp(stdgen_status_string(12345), "unknown status") == 0, "unknown status");
    CHECK(strcmp(stdgen_last_error_message(), "") == 0, "no failure yet, message '%s'", stdgen_last_error_message());
    CHECK(stdgen_set_log_callback(on_log, NULL, STDGEN_LOG_WARN) == STDGEN_STATUS_OK, "log callback");
    EXPECT_FAIL(stdgen_set_log_callback(on_log, NULL, 99), STDGEN_STATUS_INVALID_ARGUMENT, "log level 99");

    device_checks();

    /* Context: NULLs, wrong ABI, too-small descriptor. */
    stdgen_context *ctx = NULL;
    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, STDGEN_CONTEXT_VALIDATION};
    EXPECT_FAIL(stdgen_context_create(NULL, &ctx), STDGEN_STATUS_NULL_POINTER, "desc is NULL");
    CHECK(ctx == NULL, "NULL desc wrote *out");
    EXPECT_FAIL(stdgen_context_create(&cd, NULL), STDGEN_STATUS_NULL_POINTER, "out is NULL");
    stdgen_context_desc bad = cd;
    bad.abi_version = STDGEN_ABI_VERSION + 1;
    EXPECT_FAIL(stdgen_context_create(&bad, &ctx), STDGEN_STATUS_ABI_MISMATCH, "ABI version 3");
    /* An ABI 1 caller (its descriptor had the same four fields). */
    bad = cd;
    bad.abi_version = 1;
    EXPECT_FAIL(stdgen_context_create(&bad, &ctx), STDGEN_STATUS_ABI_MISMATCH, "compiled against ABI version 1");
    bad.struct_size = 12; /* the version is checked before the size: an old caller learns why */
    EXPECT_FAIL(stdgen_context_create(&bad, &ctx), STDGEN_STATUS_ABI_MISMATCH, "compiled against ABI version 1");
    bad = cd;
    bad.struct_size = 4;
    EXPECT_FAIL(stdgen_context_create(&bad, &ctx), STDGEN_STATUS_STRUCT_SIZE, "desc.struct_size = 4");
    bad = cd;
    bad.device_index = 1000;
    EXPECT_FAIL(stdgen_context_create(&bad, &ctx), STDGEN_STATUS_NO_DEVICE, "1000");
    bad = cd;
    bad.device_index = -7;
    EXPECT_FAIL(stdgen_context_create(&bad, &ctx), STDGEN_STATUS_INVALID_ARGUMENT, "device_index -7");
    CHECK(ctx == NULL, "a failed context creation wrote *out");
    CHECK(stdgen_context_create(&cd, &ctx) == STDGEN_STATUS_OK && ctx != NULL, "context");
    if (!ctx) return 1;

    /* Bad generation requests: each a named status and message, nothing written. */
    stdgen_result *r = NULL;
    stdgen_generate_desc d = small_desc();
    EXPECT_FAIL(stdgen_generate_reference(NULL, &d, &r), STDGEN_STATUS_NULL_POINTER, "ctx is NULL");
    EXPECT_FAIL(stdgen_generate_reference(ctx, NULL, &r), STDGEN_STATUS_NULL_POINTER, "desc is NULL");
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, NULL), STDGEN_STATUS_NULL_POINTER, "out is NULL");
    d.grid_x = 0;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "x = 0");
    d = small_desc();
    d.grid_z = (uint32_t)-5;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "z = 4294967291");
    d = small_desc();
    d.grid_x = d.grid_y = d.grid_z = 100000;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "x = 100000");
    d = small_desc();
    d.layers = 1u << 7;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "unknown bits 0x80");
    d = small_desc();
    d.flags = 1u << 5;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_INVALID_ARGUMENT, "flags = 0x20");
    d = small_desc();
    d.memory_budget = 1024;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_OVER_BUDGET, "1024");
    d = small_desc();
    d.flags = STDGEN_GENERATE_DENSE;
    d.grid_x = d.grid_y = 1024;
    d.grid_z = 1536;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_OVER_BUDGET, "1024x1024x1536");
    d = small_desc();
    d.struct_size = 8;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_STRUCT_SIZE, "desc.struct_size = 8");
    CHECK(r == NULL, "a failed generation wrote *out");

    /* Cancellation from the progress callback. */
    int calls = 0;
    d = small_desc();
    d.progress = cancel_at_field;
    d.progress_user_data = &calls;
    EXPECT_FAIL(stdgen_generate_reference(ctx, &d, &r), STDGEN_STATUS_CANCELLED, "cancelled");
    CHECK(r == NULL, "a cancelled generation wrote *out");
    CHECK(calls > 0, "progress called");

    /* The real path. */
    d = small_desc();
    d.layers = STDGEN_LAYER_BODY | STDGEN_LAYER_CLOTH | STDGEN_LAYER_HAIR;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_OK && r != NULL, "generate");
    if (r) {
        check_result(r, 3, "reference");
        const char *layer_names[3] = {"body", "cloth", "hair"};
        for (uint32_t i = 0; i < 3; i++) {
            stdgen_layer_view v;
            memset(&v, 0, sizeof v);
            v.struct_size = sizeof v;
            CHECK(stdgen_result_layer(r, i, &v) == STDGEN_STATUS_OK, "layer %u", i);
            CHECK(v.name && strcmp(v.name, layer_names[i]) == 0, "layer %u is %s", i, v.name);
            CHECK(v.vertex_count > 100 && v.index_count > 0 && !v.empty, "layer %s sizes %u %u", v.name, v.vertex_count,
                  v.index_count);
            /* Output frame: +Y up, so the body spans more in y than in x or z. */
            if (i == 0)
                CHECK(v.bounds_max[1] - v.bounds_min[1] > v.bounds_max[0] - v.bounds_min[0], "body is upright");
        }
        stdgen_layer_view v;
        memset(&v, 0, sizeof v);
        v.struct_size = sizeof v;
        uint32_t n = 0;
        EXPECT_FAIL(stdgen_result_layer_count(NULL, &n), STDGEN_STATUS_NULL_POINTER, "result is NULL");
        EXPECT_FAIL(stdgen_result_layer_count(r, NULL), STDGEN_STATUS_NULL_POINTER, "count is NULL");
        EXPECT_FAIL(stdgen_result_layer(r, 7, &v), STDGEN_STATUS_INVALID_ARGUMENT, "layer index 7 out of range (the result has 3 layers)");
        EXPECT_FAIL(stdgen_result_layer(NULL, 0, &v), STDGEN_STATUS_NULL_POINTER, "result is NULL");
        v.struct_size = 4;
        EXPECT_FAIL(stdgen_result_layer(r, 0, &v), STDGEN_STATUS_STRUCT_SIZE, "view.struct_size = 4");
        CHECK(v.name == NULL && v.vertex_count == 0, "a failed stdgen_result_layer wrote the view");
        EXPECT_FAIL(stdgen_result_layer(r, 0, NULL), STDGEN_STATUS_NULL_POINTER, "view is NULL");
        save_glb_checks(r, glb_path);
        stdgen_result_destroy(r);
    }
    stdgen_result_destroy(NULL);
    if (argc > 2) model_checks(ctx, argv[2], glb_path);
    stdgen_context_destroy(ctx);
    stdgen_context_destroy(NULL);
    stdgen_set_log_callback(NULL, NULL, STDGEN_LOG_WARN);
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c smoke test: all checks passed\n");
    return 0;
}
