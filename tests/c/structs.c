/* The struct_size rules of ABI 2, from C: every struct passed at its minimum size STDGEN_*_SIZE_V2 works;
 * one byte less is refused with STDGEN_STATUS_STRUCT_SIZE and a message naming the struct, the size given and
 * the minimum, and nothing is written; a bigger struct than this header knows (a newer caller) is accepted:
 * descriptors' extra bytes are ignored, out-structs are filled only up to the library's size (struct_size
 * tells how far) and the bytes beyond are left untouched; arrays of structs are walked with the caller's
 * struct_size as stride. Built by tests/c_abi.rs with -std=c11 -fsanitize=address,undefined; every struct
 * lives in an exactly-sized heap block, so a read or write past struct_size is caught.
 *
 * Usage: structs WEIGHTS.safetensors */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

enum { EXTRA = 24, JUNK = 0xA5 };

/* A heap block of `size` bytes: a copy of `src` (truncated or padded with JUNK) with struct_size = size. */
static void *sized(const void *src, size_t src_size, uint32_t size) {
    unsigned char *p = (unsigned char *)malloc(size);
    memset(p, JUNK, size);
    memcpy(p, src, src_size < size ? src_size : size);
    memcpy(p, &size, sizeof size);
    return p;
}

/* Whether bytes [from, to) of p are all JUNK. */
static int untouched(const void *p, size_t from, size_t to) {
    for (size_t i = from; i < to; i++)
        if (((const unsigned char *)p)[i] != JUNK) return 0;
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: structs WEIGHTS.safetensors\n");
        return 2;
    }
    /* The minimum sizes are this header's sizes: ABI 2 has not grown yet. */
    CHECK(sizeof(stdgen_context_desc) >= STDGEN_CONTEXT_DESC_SIZE_V2, "context desc");
    CHECK(sizeof(stdgen_device_info) >= STDGEN_DEVICE_INFO_SIZE_V2, "device info");
    CHECK(sizeof(stdgen_generate_desc) >= STDGEN_GENERATE_DESC_SIZE_V2, "generate desc");
    CHECK(sizeof(stdgen_model_desc) >= STDGEN_MODEL_DESC_SIZE_V2, "model desc");
    CHECK(sizeof(stdgen_image) >= STDGEN_IMAGE_SIZE_V2, "image");
    CHECK(sizeof(stdgen_layer_view) >= STDGEN_LAYER_VIEW_SIZE_V2, "layer view");
    CHECK(sizeof(stdgen_job_progress) >= STDGEN_JOB_PROGRESS_SIZE_V2, "job progress");
    CHECK(sizeof(stdgen_texture_view) >= STDGEN_TEXTURE_VIEW_SIZE_V2, "texture view");
    CHECK(sizeof(stdgen_generate_desc) > STDGEN_GENERATE_DESC_SIZE_V2 && sizeof(stdgen_layer_view) > STDGEN_LAYER_VIEW_SIZE_V2,
          "the grown structs are bigger than their first layouts");
    char msg[256];

    /* Context descriptor: minimum, too small, bigger. */
    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, STDGEN_CONTEXT_VALIDATION};
    stdgen_context *ctx = NULL;
    stdgen_context_desc *small = (stdgen_context_desc *)sized(&cd, sizeof cd, STDGEN_CONTEXT_DESC_SIZE_V2 - 1);
    snprintf(msg, sizeof msg, "desc.struct_size = %u is smaller than the minimum size of stdgen_context_desc, %u",
             STDGEN_CONTEXT_DESC_SIZE_V2 - 1, STDGEN_CONTEXT_DESC_SIZE_V2);
    EXPECT_FAIL(stdgen_context_create(small, &ctx), STDGEN_STATUS_STRUCT_SIZE, msg);
    CHECK(ctx == NULL, "a refused context wrote *out");
    free(small);
    stdgen_context_desc *big = (stdgen_context_desc *)sized(&cd, sizeof cd, sizeof cd + EXTRA);
    CHECK(stdgen_context_create(big, &ctx) == STDGEN_STATUS_OK && ctx, "context from a bigger descriptor");
    free(big);
    stdgen_context_destroy(ctx);
    ctx = NULL;
    stdgen_context_desc *min = (stdgen_context_desc *)sized(&cd, sizeof cd, STDGEN_CONTEXT_DESC_SIZE_V2);
    CHECK(stdgen_context_create(min, &ctx) == STDGEN_STATUS_OK && ctx, "context from a minimum descriptor");
    free(min);
    if (!ctx) return 1;

    /* Device list: out[0].struct_size sets the stride; entries are filled to the library's size. */
    uint32_t n = 0;
    CHECK(stdgen_device_list(NULL, 0, &n) == STDGEN_STATUS_OK && n > 0, "device count");
    {
        const size_t stride = sizeof(stdgen_device_info) + EXTRA;
        unsigned char *buf = (unsigned char *)malloc(stride * n);
        memset(buf, JUNK, stride * n);
        uint32_t size = (uint32_t)stride, count = 0;
        memcpy(buf, &size, sizeof size);
        CHECK(stdgen_device_list((stdgen_device_info *)buf, n, &count) == STDGEN_STATUS_OK && count == n, "list (big)");
        for (uint32_t i = 0; i < n; i++) {
            stdgen_device_info d;
            memcpy(&d, buf + i * stride, sizeof d);
            CHECK(d.struct_size == sizeof d, "device %u: struct_size %u", i, d.struct_size);
            CHECK(d.index == i && strlen(d.name) > 0, "device %u: index %u name '%s'", i, d.index, d.name);
            CHECK(untouched(buf + i * stride, sizeof d, stride), "device %u: bytes past the library's size written", i);
        }
        memset(buf, JUNK, stride * n);
        size = STDGEN_DEVICE_INFO_SIZE_V2 - 1;
        memcpy(buf, &size, sizeof size);
        snprintf(msg, sizeof msg, "out[0].struct_size = %u is smaller than the minimum size of stdgen_device_info, %u",
                 size, STDGEN_DEVICE_INFO_SIZE_V2);
        EXPECT_FAIL(stdgen_device_list((stdgen_device_info *)buf, n, &count), STDGEN_STATUS_STRUCT_SIZE, msg);
        CHECK(untouched(buf, 4, stride * n), "a refused list wrote entries");
        free(buf);
    }

    /* Generation descriptor at the minimum size, too small, and bigger (through a job). */
    stdgen_generate_desc gd;
    memset(&gd, 0, sizeof gd);
    gd.struct_size = sizeof gd;
    gd.grid_x = gd.grid_y = 16;
    gd.grid_z = 24;
    gd.layers = STDGEN_LAYER_BODY;
    stdgen_result *r = NULL;
    stdgen_generate_desc *g = (stdgen_generate_desc *)sized(&gd, sizeof gd, STDGEN_GENERATE_DESC_SIZE_V2 - 1);
    snprintf(msg, sizeof msg, "desc.struct_size = %u is smaller than the minimum size of stdgen_generate_desc, %u",
             STDGEN_GENERATE_DESC_SIZE_V2 - 1, STDGEN_GENERATE_DESC_SIZE_V2);
    EXPECT_FAIL(stdgen_generate_reference(ctx, g, &r), STDGEN_STATUS_STRUCT_SIZE, msg);
    stdgen_job *job = NULL;
    EXPECT_FAIL(stdgen_job_submit_reference(ctx, g, &job), STDGEN_STATUS_STRUCT_SIZE, msg);
    CHECK(r == NULL && job == NULL, "a refused descriptor wrote an output");
    free(g);
    g = (stdgen_generate_desc *)sized(&gd, sizeof gd, sizeof gd + EXTRA);
    CHECK(stdgen_job_submit_reference(ctx, g, &job) == STDGEN_STATUS_OK && job, "job from a bigger descriptor");
    free(g); /* the job copied what it needs */
    g = (stdgen_generate_desc *)sized(&gd, sizeof gd, STDGEN_GENERATE_DESC_SIZE_V2);
    CHECK(stdgen_generate_reference(ctx, g, &r) == STDGEN_STATUS_OK && r, "generate from a minimum descriptor");
    free(g);

    /* Job progress: minimum, too small (nothing written), bigger (bytes beyond untouched). */
    if (job) {
        stdgen_job_progress *p = (stdgen_job_progress *)sized(&(stdgen_job_progress){0}, 0, STDGEN_JOB_PROGRESS_SIZE_V2 - 1);
        snprintf(msg, sizeof msg, "progress.struct_size = %u is smaller than the minimum size of stdgen_job_progress, %u",
                 STDGEN_JOB_PROGRESS_SIZE_V2 - 1, STDGEN_JOB_PROGRESS_SIZE_V2);
        EXPECT_FAIL(stdgen_job_poll(job, p), STDGEN_STATUS_STRUCT_SIZE, msg);
        CHECK(untouched(p, 4, STDGEN_JOB_PROGRESS_SIZE_V2 - 1), "a refused poll wrote the struct");
        free(p);
        CHECK(stdgen_job_wait(job, STDGEN_WAIT_FOREVER) == STDGEN_STATUS_OK, "wait");
        p = (stdgen_job_progress *)sized(&(stdgen_job_progress){0}, 0, sizeof(stdgen_job_progress) + EXTRA);
        CHECK(stdgen_job_poll(job, p) == STDGEN_STATUS_OK && p->state == STDGEN_JOB_DONE, "poll (big): state %u", p->state);
        CHECK(p->struct_size == sizeof *p, "poll (big) set struct_size %u", p->struct_size);
        CHECK(untouched(p, sizeof *p, sizeof *p + EXTRA), "poll (big) wrote past the library's size");
        free(p);
        p = (stdgen_job_progress *)sized(&(stdgen_job_progress){0}, 0, STDGEN_JOB_PROGRESS_SIZE_V2);
        CHECK(stdgen_job_poll(job, p) == STDGEN_STATUS_OK && p->state == STDGEN_JOB_DONE, "poll (minimum)");
        free(p);
        stdgen_result *rj = NULL;
        CHECK(stdgen_job_take_result(job, &rj) == STDGEN_STATUS_OK && rj, "take");
        if (rj && r) CHECK(check_result(rj, 1, "job") == check_result(r, 1, "sync"), "job and call differ");
        stdgen_result_destroy(rj);
        stdgen_job_destroy(job);
    }

    /* Layer view: minimum, too small (nothing written), bigger (bytes beyond untouched). */
    if (r) {
        stdgen_layer_view *v = (stdgen_layer_view *)sized(&(stdgen_layer_view){0}, 0, STDGEN_LAYER_VIEW_SIZE_V2 - 1);
        snprintf(msg, sizeof msg, "view.struct_size = %u is smaller than the minimum size of stdgen_layer_view, %u",
                 STDGEN_LAYER_VIEW_SIZE_V2 - 1, STDGEN_LAYER_VIEW_SIZE_V2);
        EXPECT_FAIL(stdgen_result_layer(r, 0, v), STDGEN_STATUS_STRUCT_SIZE, msg);
        CHECK(untouched(v, 4, STDGEN_LAYER_VIEW_SIZE_V2 - 1), "a refused view was written");
        free(v);
        v = (stdgen_layer_view *)sized(&(stdgen_layer_view){0}, 0, sizeof(stdgen_layer_view) + EXTRA);
        CHECK(stdgen_result_layer(r, 0, v) == STDGEN_STATUS_OK && v->struct_size == sizeof *v, "view (big): size %u",
              v->struct_size);
        CHECK(untouched(v, sizeof *v, sizeof *v + EXTRA), "view (big) written past the library's size");
        stdgen_layer_view *m = (stdgen_layer_view *)sized(&(stdgen_layer_view){0}, 0, STDGEN_LAYER_VIEW_SIZE_V2);
        CHECK(stdgen_result_layer(r, 0, m) == STDGEN_STATUS_OK, "view (minimum)");
        /* A minimum-size view is filled to its size and says so; what it holds equals the big view's. */
        CHECK(m->struct_size == STDGEN_LAYER_VIEW_SIZE_V2, "view (minimum): struct_size %u", m->struct_size);
        CHECK(memcmp((char *)m + 4, (char *)v + 4, STDGEN_LAYER_VIEW_SIZE_V2 - 4) == 0, "minimum and big views differ");
        check_view(m, "minimum view");
        free(m);
        free(v);
        stdgen_result_destroy(r);
    }

    /* Model descriptor and image arrays. */
    stdgen_model_desc md;
    memset(&md, 0, sizeof md);
    md.struct_size = sizeof md;
    md.path = argv[1];
    stdgen_model *model = NULL;
    stdgen_model_desc *mp = (stdgen_model_desc *)sized(&md, sizeof md, STDGEN_MODEL_DESC_SIZE_V2 - 1);
    snprintf(msg, sizeof msg, "desc.struct_size = %u is smaller than the minimum size of stdgen_model_desc, %u",
             STDGEN_MODEL_DESC_SIZE_V2 - 1, STDGEN_MODEL_DESC_SIZE_V2);
    EXPECT_FAIL(stdgen_model_load(ctx, mp, &model), STDGEN_STATUS_STRUCT_SIZE, msg);
    free(mp);
    mp = (stdgen_model_desc *)sized(&md, sizeof md, sizeof md + EXTRA);
    CHECK(stdgen_model_load(ctx, mp, &model) == STDGEN_STATUS_OK && model, "model from a bigger descriptor");
    free(mp);
    if (model) {
        /* Six views in one block, each sizeof + EXTRA bytes apart (a newer caller's array). */
        enum { W = 8, H = 8 };
        static uint8_t px[W * H * 4];
        for (size_t i = 0; i < sizeof px; i++) px[i] = (uint8_t)(i * 13);
        const size_t stride = sizeof(stdgen_image) + EXTRA;
        unsigned char *arr = (unsigned char *)malloc(6 * stride);
        memset(arr, JUNK, 6 * stride);
        for (int i = 0; i < 6; i++) {
            stdgen_image im;
            memset(&im, 0, sizeof im);
            im.struct_size = (uint32_t)stride;
            im.format = STDGEN_PIXEL_RGBA8;
            im.pixels = px;
            im.width = W;
            im.height = H;
            im.row_stride = W * 4;
            memcpy(arr + i * stride, &im, sizeof im);
        }
        /* A bad entry is found at its stride and named. */
        uint32_t bad_format = 9;
        memcpy(arr + 4 * stride + offsetof(stdgen_image, format), &bad_format, 4);
        EXPECT_FAIL(stdgen_job_submit_images(ctx, model, (const stdgen_image *)arr, 6, &gd, &job),
                    STDGEN_STATUS_INVALID_ARGUMENT, "views[4].format = 9");
        bad_format = STDGEN_PIXEL_RGBA8;
        memcpy(arr + 4 * stride + offsetof(stdgen_image, format), &bad_format, 4);
        uint32_t other = (uint32_t)sizeof(stdgen_image);
        memcpy(arr + 2 * stride, &other, 4);
        snprintf(msg, sizeof msg, "views[2].struct_size = %u differs from views[0].struct_size = %u", other,
                 (uint32_t)stride);
        EXPECT_FAIL(stdgen_job_submit_images(ctx, model, (const stdgen_image *)arr, 6, &gd, &job),
                    STDGEN_STATUS_INVALID_ARGUMENT, msg);
        other = (uint32_t)stride;
        memcpy(arr + 2 * stride, &other, 4);
        /* The appended generation options are read on the image path too: an absurd one is named, nothing runs. */
        {
            stdgen_generate_desc bad = gd;
            bad.texture_size = 5000;
            r = NULL;
            job = NULL;
            EXPECT_FAIL(stdgen_generate_from_images(ctx, model, (const stdgen_image *)arr, 6, &bad, &r),
                        STDGEN_STATUS_INVALID_ARGUMENT, "texture size 5000 is out of range");
            bad.texture_size = 0;
            bad.min_island_voxels = -2.0f;
            EXPECT_FAIL(stdgen_job_submit_images(ctx, model, (const stdgen_image *)arr, 6, &bad, &job),
                        STDGEN_STATUS_INVALID_ARGUMENT, "desc.min_island_voxels = -2");
            CHECK(r == NULL && job == NULL, "refused options wrote an output");
        }
        r = NULL;
        CHECK(stdgen_generate_from_images(ctx, model, (const stdgen_image *)arr, 6, &gd, &r) == STDGEN_STATUS_OK && r,
              "generate from an array of bigger images");
        if (r) check_result(r, 1, "bigger images");
        stdgen_result_destroy(r);
        /* The same views at the minimum size, one byte too small. */
        stdgen_image ims[6];
        for (int i = 0; i < 6; i++) {
            memcpy(&ims[i], arr + i * stride, sizeof ims[i]);
            ims[i].struct_size = STDGEN_IMAGE_SIZE_V2;
        }
        ims[0].struct_size = STDGEN_IMAGE_SIZE_V2 - 1;
        snprintf(msg, sizeof msg, "views[0].struct_size = %u is smaller than the minimum size of stdgen_image, %u",
                 STDGEN_IMAGE_SIZE_V2 - 1, STDGEN_IMAGE_SIZE_V2);
        r = NULL;
        EXPECT_FAIL(stdgen_generate_from_images(ctx, model, ims, 6, &gd, &r), STDGEN_STATUS_STRUCT_SIZE, msg);
        CHECK(r == NULL, "refused views wrote *out");
        free(arr);
        stdgen_model_destroy(model);
    }
    stdgen_context_destroy(ctx);
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c structs test: minimum, smaller and bigger sizes of 7 structs, all checks passed\n");
    return 0;
}
