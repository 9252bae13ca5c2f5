/* The header's thread-safety promise: "a context may be shared between threads", "one context and one model
 * may serve several threads at once", the last error message is per thread, a cancelled call returns
 * STDGEN_STATUS_CANCELLED and writes nothing. Several pthreads share one context and one model; some
 * generate, some cancel through the progress callback; every result is compared with the same request made
 * alone on the main thread (generation is deterministic). Built by tests/c_abi.rs with -std=c11 -pthread
 * -fsanitize=address,undefined and run under LeakSanitizer.
 *
 * Usage: threads WEIGHTS.safetensors */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

#include <pthread.h>

/* Small grids: lavapipe shares two cores between all threads. */
static stdgen_generate_desc reference_desc(void) {
    stdgen_generate_desc d;
    memset(&d, 0, sizeof d);
    d.struct_size = sizeof d;
    d.grid_x = d.grid_y = 32;
    d.grid_z = 48;
    d.layers = STDGEN_LAYER_BODY | STDGEN_LAYER_CLOTH | STDGEN_LAYER_HAIR;
    return d;
}

static stdgen_generate_desc model_desc(void) {
    stdgen_generate_desc d = reference_desc();
    d.grid_x = d.grid_y = 16;
    d.grid_z = 24;
    d.layers = STDGEN_LAYER_WHOLE | STDGEN_LAYER_BODY;
    return d;
}

enum { W = 40, H = 36 };
static uint8_t pixels[6][W * H * 3];
static stdgen_image views[6];

static void make_views(void) {
    for (int v = 0; v < 6; v++) {
        for (int i = 0; i < W * H; i++) {
            pixels[v][3 * i] = (uint8_t)(i * 7 + v * 31);
            pixels[v][3 * i + 1] = (uint8_t)(i / W * 5);
            pixels[v][3 * i + 2] = (uint8_t)(200 - v * 9);
        }
        views[v].struct_size = sizeof views[v];
        views[v].pixels = pixels[v];
        views[v].width = W;
        views[v].height = H;
        views[v].row_stride = W * 3;
        views[v].format = STDGEN_PIXEL_RGB8;
    }
}

/* Cancels at the first report of stage `stage`; counts the calls and checks they come on the caller's
 * thread (the header: "called on the thread that made the call"). */
typedef struct {
    uint32_t stage;
    int calls;
    pthread_t thread;
    int wrong_thread;
} cancel_at;

static int cancel_cb(void *user, uint32_t stage, float fraction) {
    cancel_at *c = (cancel_at *)user;
    c->calls++;
    if (!pthread_equal(pthread_self(), c->thread)) c->wrong_thread++;
    if (!(fraction >= 0.0f && fraction <= 1.0f)) c->wrong_thread += 1000;
    return stage == c->stage;
}

typedef enum { GEN_REFERENCE, GEN_MODEL, CANCEL_REFERENCE, CANCEL_MODEL } job_kind;

static const char *kind_name[] = {"reference", "model", "cancel reference", "cancel model"};

typedef struct {
    job_kind kind;
    int index;
    const stdgen_context *ctx;
    const stdgen_model *model;
    uint64_t want_reference, want_model;
    pthread_barrier_t *start;
    int failures;
    int generations;
} job;

static void *run_job(void *arg) {
    job *j = (job *)arg;
    char what[64];
    snprintf(what, sizeof what, "thread %d (%s)", j->index, kind_name[j->kind]);
    pthread_barrier_wait(j->start);
    /* A failure of this thread's own, whose message must survive the other threads' failures. */
    stdgen_generate_desc bad = reference_desc();
    bad.grid_y = 0;
    EXPECT_FAIL(stdgen_generate_reference(j->ctx, &bad, &(stdgen_result *){NULL}), STDGEN_STATUS_INVALID_ARGUMENT, "y = 0");
    for (int round = 0; round < 2; round++) {
        stdgen_result *r = NULL;
        cancel_at c = {0, 0, pthread_self(), 0};
        stdgen_generate_desc d = (j->kind == GEN_MODEL || j->kind == CANCEL_MODEL) ? model_desc() : reference_desc();
        switch (j->kind) {
        case GEN_REFERENCE:
            CHECK(stdgen_generate_reference(j->ctx, &d, &r) == STDGEN_STATUS_OK && r, "%s: generate", what);
            if (r) CHECK(check_result(r, 3, what) == j->want_reference, "%s: differs from the single-threaded result", what);
            break;
        case GEN_MODEL:
            CHECK(stdgen_generate_from_images(j->ctx, j->model, views, 6, &d, &r) == STDGEN_STATUS_OK && r,
                  "%s: generate", what);
            if (r) CHECK(check_result(r, 2, what) == j->want_model, "%s: differs from the single-threaded result", what);
            break;
        case CANCEL_REFERENCE:
            /* Round 0 in the proposal, round 1 in the fine field evaluation. */
            c.stage = round == 0 ? STDGEN_STAGE_PROPOSAL : STDGEN_STAGE_FIELD;
            d.progress = cancel_cb;
            d.progress_user_data = &c;
            EXPECT_FAIL(stdgen_generate_reference(j->ctx, &d, &r), STDGEN_STATUS_CANCELLED, "cancelled");
            CHECK(r == NULL && c.calls > 0, "%s: cancelled call wrote *out or never reported progress", what);
            break;
        case CANCEL_MODEL:
            /* Round 0 in the network, round 1 in the extraction. */
            c.stage = round == 0 ? STDGEN_STAGE_NETWORK : STDGEN_STAGE_EXTRACT;
            d.progress = cancel_cb;
            d.progress_user_data = &c;
            EXPECT_FAIL(stdgen_generate_from_images(j->ctx, j->model, views, 6, &d, &r), STDGEN_STATUS_CANCELLED,
                        "cancelled");
            CHECK(r == NULL && c.calls > 0, "%s: cancelled call wrote *out or never reported progress", what);
            break;
        }
        CHECK(c.wrong_thread == 0, "%s: progress called on another thread or with a bad fraction", what);
        if (r) j->generations++;
        stdgen_result_destroy(r);
    }
    if (j->kind == GEN_REFERENCE || j->kind == GEN_MODEL)
        CHECK(strstr(stdgen_last_error_message(), "y = 0") != NULL, "%s: its own last error was replaced", what);
    j->failures = failures;
    return NULL;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: threads WEIGHTS.safetensors\n");
        return 2;
    }
    make_views();
    stdgen_context *ctx = NULL;
    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, STDGEN_CONTEXT_VALIDATION};
    CHECK(stdgen_context_create(&cd, &ctx) == STDGEN_STATUS_OK && ctx, "context");
    if (!ctx) return 1;
    stdgen_model *model = NULL;
    stdgen_model_desc md;
    memset(&md, 0, sizeof md);
    md.struct_size = sizeof md;
    md.path = argv[1];
    CHECK(stdgen_model_load(ctx, &md, &model) == STDGEN_STATUS_OK && model, "model");
    if (!model) return 1;

    /* The expected results, made alone. */
    stdgen_result *r = NULL;
    stdgen_generate_desc d = reference_desc();
    uint64_t want_reference = 0, want_model = 0;
    CHECK(stdgen_generate_reference(ctx, &d, &r) == STDGEN_STATUS_OK && r, "reference alone");
    if (r) want_reference = check_result(r, 3, "reference alone");
    stdgen_result_destroy(r);
    r = NULL;
    d = model_desc();
    CHECK(stdgen_generate_from_images(ctx, model, views, 6, &d, &r) == STDGEN_STATUS_OK && r, "model alone");
    if (r) want_model = check_result(r, 2, "model alone");
    stdgen_result_destroy(r);

    enum { N = 6 };
    const job_kind kinds[N] = {GEN_REFERENCE, GEN_MODEL, CANCEL_REFERENCE, CANCEL_MODEL, GEN_REFERENCE, GEN_MODEL};
    pthread_barrier_t start;
    pthread_barrier_init(&start, NULL, N);
    job jobs[N];
    pthread_t threads[N];
    for (int i = 0; i < N; i++) {
        jobs[i] = (job){kinds[i], i, ctx, model, want_reference, want_model, &start, 0, 0};
        CHECK(pthread_create(&threads[i], NULL, run_job, &jobs[i]) == 0, "pthread_create %d", i);
    }
    int generations = 0, thread_failures = 0;
    for (int i = 0; i < N; i++) {
        pthread_join(threads[i], NULL);
        thread_failures += jobs[i].failures;
        generations += jobs[i].generations;
    }
    pthread_barrier_destroy(&start);
    CHECK(generations == 8, "%d generations succeeded, expected 8", generations);
    stdgen_model_destroy(model);
    stdgen_context_destroy(ctx);
    failures += thread_failures;
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c threads test: %d threads, %d generations, 4 cancellations, all checks passed\n", N, generations);
    return 0;
}
