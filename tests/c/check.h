/* Shared by the C tests (smoke.c, threads.c): checks that count failures, and a reader of layer views that
 * touches every element of every borrowed array (so AddressSanitizer catches a bad pointer or length) and
 * checks what the header promises about it. */
#ifndef STDGEN_TEST_CHECK_H
#define STDGEN_TEST_CHECK_H

#include "stdgen.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
#define CHECK_THREAD_LOCAL _Thread_local
#else
#define CHECK_THREAD_LOCAL __thread /* smoke.c is C99: the GNU spelling */
#endif

/* Failures of the calling thread's checks (each thread of threads.c counts its own). */
static CHECK_THREAD_LOCAL int failures = 0;

#define CHECK(cond, ...)                                                                                      \
    do {                                                                                                      \
        if (!(cond)) {                                                                                        \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                                  \
            fprintf(stderr, __VA_ARGS__);                                                                     \
            fprintf(stderr, " (last error: %s)\n", stdgen_last_error_message());                              \
            failures++;                                                                                       \
        }                                                                                                     \
    } while (0)

/* A call that must fail with `status`, and whose message (stdgen_last_error_message) names the offending
 * value: `needle` must occur in it. */
#define EXPECT_FAIL(call, status, needle)                                                                     \
    do {                                                                                                      \
        stdgen_status s_ = (call);                                                                            \
        CHECK(s_ == (status), "%s returned %s, expected %s", #call, stdgen_status_string(s_),                 \
              stdgen_status_string(status));                                                                  \
        CHECK(strstr(stdgen_last_error_message(), (needle)) != NULL, "the message of %s does not name '%s'", \
              #call, (needle));                                                                               \
    } while (0)

/* FNV-1a over bytes, to compare two results without keeping them. */
static uint64_t fnv1a(uint64_t h, const void *data, size_t n) {
    const unsigned char *p = (const unsigned char *)data;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}

static const char *layer_name(uint32_t semantic) {
    switch (semantic) {
    case STDGEN_LAYER_WHOLE: return "whole";
    case STDGEN_LAYER_NOHAIR: return "nohair";
    case STDGEN_LAYER_BODY: return "body";
    case STDGEN_LAYER_CLOTH: return "cloth";
    case STDGEN_LAYER_HAIR: return "hair";
    default: return NULL;
    }
}

/* Reads every element of `v` (positions, normals, colours, indices, name) and checks the header's promises:
 * finite positions inside the bounds (which are their exact minimum and maximum), unit normals (or zero),
 * RGBA colours in [0, 1] with alpha 1, indices below the vertex count, a name matching the semantic bit.
 * Returns a hash of the arrays. */
static uint64_t check_view(const stdgen_layer_view *v, const char *what) {
    uint64_t h = 1469598103934665603ull;
    const char *want = layer_name(v->semantic);
    CHECK(want != NULL, "%s: semantic %u is not one STDGEN_LAYER_* bit", what, v->semantic);
    CHECK(v->name != NULL, "%s: NULL name", what);
    if (v->name && want) CHECK(strcmp(v->name, want) == 0, "%s: name '%s' for semantic %u", what, v->name, v->semantic);
    CHECK(v->index_count % 3 == 0, "%s: %u indices", what, v->index_count);
    CHECK(v->empty <= 1, "%s: empty = %u", what, v->empty);
    if (v->empty) CHECK(v->vertex_count == 0 && v->index_count == 0, "%s: empty layer with %u vertices", what, v->vertex_count);
    if (v->vertex_count > 0) {
        CHECK(v->positions && v->normals && v->colors, "%s: NULL vertex arrays", what);
        if (!(v->positions && v->normals && v->colors)) return h;
    }
    if (v->index_count > 0) {
        CHECK(v->indices != NULL, "%s: NULL indices", what);
        if (!v->indices) return h;
    }
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    uint32_t bad_pos = 0, bad_normal = 0, bad_colour = 0, bad_index = 0;
    for (uint32_t k = 0; k < v->vertex_count; k++) {
        float n2 = 0.0f;
        for (int a = 0; a < 3; a++) {
            float p = v->positions[3 * k + a];
            if (!isfinite(p)) bad_pos++;
            if (p < lo[a]) lo[a] = p;
            if (p > hi[a]) hi[a] = p;
            float n = v->normals[3 * k + a];
            if (!isfinite(n)) bad_normal++;
            n2 += n * n;
        }
        if (!(n2 == 0.0f || fabsf(sqrtf(n2) - 1.0f) <= 1e-4f)) bad_normal++;
        for (int c = 0; c < 4; c++) {
            float x = v->colors[4 * k + c];
            if (!(x >= 0.0f && x <= 1.0f) || (c == 3 && x != 1.0f)) bad_colour++;
        }
    }
    for (uint32_t k = 0; k < v->index_count; k++)
        if (v->indices[k] >= v->vertex_count) bad_index++;
    CHECK(bad_pos == 0, "%s: %u non-finite position values", what, bad_pos);
    CHECK(bad_normal == 0, "%s: %u normals neither unit nor zero", what, bad_normal);
    CHECK(bad_colour == 0, "%s: %u colour values outside [0, 1] or alpha != 1", what, bad_colour);
    CHECK(bad_index == 0, "%s: %u indices >= vertex count %u", what, bad_index, v->vertex_count);
    if (v->vertex_count > 0)
        for (int a = 0; a < 3; a++)
            CHECK(v->bounds_min[a] == lo[a] && v->bounds_max[a] == hi[a],
                  "%s: bounds axis %d [%g, %g], vertices span [%g, %g]", what, a, v->bounds_min[a], v->bounds_max[a],
                  lo[a], hi[a]);
    h = fnv1a(h, v->positions, sizeof(float) * 3 * (size_t)v->vertex_count);
    h = fnv1a(h, v->normals, sizeof(float) * 3 * (size_t)v->vertex_count);
    h = fnv1a(h, v->colors, sizeof(float) * 4 * (size_t)v->vertex_count);
    h = fnv1a(h, v->indices, sizeof(uint32_t) * (size_t)v->index_count);
    h = fnv1a(h, v->name, strlen(v->name));
    return h;
}

/* Checks every layer of `r` (count `want_layers`, in level order) through views in exactly-sized heap
 * blocks (so a write past struct_size is caught); returns the hash of all of them. */
static uint64_t check_result(const stdgen_result *r, uint32_t want_layers, const char *what) {
    uint32_t n = 0;
    CHECK(stdgen_result_layer_count(r, &n) == STDGEN_STATUS_OK && n == want_layers, "%s: %u layers, expected %u",
          what, n, want_layers);
    uint64_t h = 1469598103934665603ull;
    uint32_t last_semantic = 0;
    for (uint32_t i = 0; i < n; i++) {
        stdgen_layer_view *v = (stdgen_layer_view *)calloc(1, sizeof *v);
        if (!v) return h;
        v->struct_size = sizeof *v;
        char label[64];
        snprintf(label, sizeof label, "%s layer %u", what, i);
        CHECK(stdgen_result_layer(r, i, v) == STDGEN_STATUS_OK, "%s", label);
        CHECK(v->semantic > last_semantic, "%s: layers not in level order", label);
        last_semantic = v->semantic;
        uint64_t lh = check_view(v, label);
        h = fnv1a(h, &lh, sizeof lh);
        free(v);
    }
    return h;
}

#endif
