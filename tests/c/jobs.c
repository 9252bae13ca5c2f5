/* Jobs from C: three jobs at once on one context (two of them on one model), polled from a loop the way a
 * game polls once per frame; a cancelled job; a wait that times out; a job destroyed while it runs (with
 * its context and model released first); every state the header promises checked as it is seen. Results
 * are compared with the same requests made synchronously (generation is deterministic). Built by
 * tests/c_abi.rs with -std=c11 -pthread -fsanitize=address,undefined and run under LeakSanitizer.
 *
 * Usage: jobs WEIGHTS.safetensors */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

#include <time.h>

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

static void sleep_ms(long ms) {
    struct timespec t = {ms / 1000, (ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + t.tv_nsec * 1e-9;
}

/* What one poll loop saw of a job. */
typedef struct {
    uint32_t last_state, last_stage, polls, went_back;
    float last_fraction;
} seen;

/* One poll of `job`: states only move forward (queued < running < done/failed/cancelled), stages only
 * forward, fractions in [0, 1]. Returns the state. */
static uint32_t poll_once(stdgen_job *job, seen *s, const char *what) {
    stdgen_job_progress p;
    memset(&p, 0, sizeof p);
    p.struct_size = sizeof p;
    CHECK(stdgen_job_poll(job, &p) == STDGEN_STATUS_OK, "%s: poll", what);
    CHECK(p.struct_size == sizeof p, "%s: poll set struct_size %u", what, p.struct_size);
    CHECK(p.state >= STDGEN_JOB_QUEUED && p.state <= STDGEN_JOB_CANCELLED, "%s: state %u", what, p.state);
    CHECK(p.stage <= STDGEN_STAGE_EXTRACT, "%s: stage %u", what, p.stage);
    CHECK(p.fraction >= 0.0f && p.fraction <= 1.0f, "%s: fraction %g", what, p.fraction);
    if (p.state < s->last_state || (p.state == s->last_state && p.stage < s->last_stage)) s->went_back++;
    if (p.state == STDGEN_JOB_FAILED || p.state == STDGEN_JOB_CANCELLED)
        CHECK(p.status != STDGEN_STATUS_OK, "%s: ended %u with status OK", what, p.state);
    else
        CHECK(p.status == STDGEN_STATUS_OK, "%s: state %u with status %u", what, p.state, p.status);
    s->last_state = p.state;
    s->last_stage = p.stage;
    s->last_fraction = p.fraction;
    s->polls++;
    return p.state;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: jobs WEIGHTS.safetensors\n");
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

    /* The expected results, made synchronously. */
    stdgen_result *r = NULL;
    stdgen_generate_desc rd = reference_desc(), mdsc = model_desc();
    uint64_t want_reference = 0, want_model = 0;
    CHECK(stdgen_generate_reference(ctx, &rd, &r) == STDGEN_STATUS_OK && r, "reference, synchronous");
    if (r) want_reference = check_result(r, 3, "reference, synchronous");
    stdgen_result_destroy(r);
    r = NULL;
    CHECK(stdgen_generate_from_images(ctx, model, views, 6, &mdsc, &r) == STDGEN_STATUS_OK && r, "model, synchronous");
    if (r) want_model = check_result(r, 2, "model, synchronous");
    stdgen_result_destroy(r);
    r = NULL;

    /* Bad submissions fail at once, naming the value, and create no job. */
    stdgen_job *job = NULL;
    EXPECT_FAIL(stdgen_job_submit_reference(NULL, &rd, &job), STDGEN_STATUS_NULL_POINTER, "ctx is NULL");
    EXPECT_FAIL(stdgen_job_submit_reference(ctx, &rd, NULL), STDGEN_STATUS_NULL_POINTER, "job is NULL");
    stdgen_generate_desc bad = rd;
    bad.grid_y = 0;
    EXPECT_FAIL(stdgen_job_submit_reference(ctx, &bad, &job), STDGEN_STATUS_INVALID_ARGUMENT, "y = 0");
    EXPECT_FAIL(stdgen_job_submit_images(ctx, model, views, 5, &mdsc, &job), STDGEN_STATUS_INVALID_ARGUMENT,
                "view_count = 5");
    EXPECT_FAIL(stdgen_job_submit_images(ctx, NULL, views, 6, &mdsc, &job), STDGEN_STATUS_NULL_POINTER, "model is NULL");
    CHECK(job == NULL, "a refused submission wrote *job");
    EXPECT_FAIL(stdgen_job_poll(NULL, NULL), STDGEN_STATUS_NULL_POINTER, "job is NULL");
    EXPECT_FAIL(stdgen_job_wait(NULL, 0), STDGEN_STATUS_NULL_POINTER, "job is NULL");
    EXPECT_FAIL(stdgen_job_cancel(NULL), STDGEN_STATUS_NULL_POINTER, "job is NULL");
    EXPECT_FAIL(stdgen_job_take_result(NULL, &r), STDGEN_STATUS_NULL_POINTER, "job is NULL");
    stdgen_job_destroy(NULL);

    /* Three jobs at once on one context (two of them on one model), polled from one loop. Submission returns
     * at once. */
    stdgen_job *a = NULL, *b = NULL, *c = NULL;
    double t0 = now_s();
    CHECK(stdgen_job_submit_reference(ctx, &rd, &a) == STDGEN_STATUS_OK && a, "submit reference");
    CHECK(stdgen_job_submit_images(ctx, model, views, 6, &mdsc, &b) == STDGEN_STATUS_OK && b, "submit images");
    CHECK(stdgen_job_submit_images(ctx, model, views, 6, &mdsc, &c) == STDGEN_STATUS_OK && c, "submit images again");
    double submit_s = now_s() - t0;
    /* The caller's pixels may change once the job is submitted: the job converted them already. */
    memset(pixels, 0, sizeof pixels);
    if (!a || !b || !c) return 1;
    EXPECT_FAIL(stdgen_job_take_result(a, &r), STDGEN_STATUS_NOT_READY, "has not finished");
    EXPECT_FAIL(stdgen_job_poll(a, &(stdgen_job_progress){.struct_size = 4}), STDGEN_STATUS_STRUCT_SIZE,
                "progress.struct_size = 4");
    seen sa = {0, 0, 0, 0, 0.0f}, sb = {0, 0, 0, 0, 0.0f}, sc = {0, 0, 0, 0, 0.0f};
    uint32_t both_running = 0;
    double tp = now_s(), longest_poll = 0.0;
    for (;;) {
        double p0 = now_s();
        uint32_t xa = poll_once(a, &sa, "job a"), xb = poll_once(b, &sb, "job b"), xc = poll_once(c, &sc, "job c");
        double dt = now_s() - p0;
        if (dt > longest_poll) longest_poll = dt;
        if (xa == STDGEN_JOB_RUNNING && xb == STDGEN_JOB_RUNNING) both_running++;
        if (xa >= STDGEN_JOB_DONE && xb >= STDGEN_JOB_DONE && xc >= STDGEN_JOB_DONE) break;
        CHECK(now_s() - tp < 600.0, "jobs did not finish in 600 s");
        if (now_s() - tp >= 600.0) return 1;
        sleep_ms(5);
    }
    CHECK(sa.last_state == STDGEN_JOB_DONE && sb.last_state == STDGEN_JOB_DONE && sc.last_state == STDGEN_JOB_DONE,
          "states %u %u %u", sa.last_state, sb.last_state, sc.last_state);
    CHECK(sa.went_back == 0 && sb.went_back == 0 && sc.went_back == 0, "state or stage went backwards");
    CHECK(sa.last_stage == STDGEN_STAGE_EXTRACT && sb.last_stage == STDGEN_STAGE_EXTRACT && sa.last_fraction == 1.0f &&
              sb.last_fraction == 1.0f,
          "last stages %u %u at %g %g", sa.last_stage, sb.last_stage, sa.last_fraction, sb.last_fraction);
    CHECK(both_running > 0, "the two jobs never ran at the same time (%u polls)", sa.polls);
    CHECK(stdgen_job_wait(a, 0) == STDGEN_STATUS_OK, "wait on a finished job");
    stdgen_result *ra = NULL, *rb = NULL, *rc = NULL;
    CHECK(stdgen_job_take_result(a, &ra) == STDGEN_STATUS_OK && ra, "take a");
    CHECK(stdgen_job_take_result(b, &rb) == STDGEN_STATUS_OK && rb, "take b");
    CHECK(stdgen_job_take_result(c, &rc) == STDGEN_STATUS_OK && rc, "take c");
    r = NULL;
    EXPECT_FAIL(stdgen_job_take_result(a, &r), STDGEN_STATUS_NOT_READY, "already taken");
    CHECK(r == NULL, "a second take wrote *result");
    /* The result outlives its job. */
    stdgen_job_destroy(a);
    stdgen_job_destroy(b);
    stdgen_job_destroy(c);
    if (ra) CHECK(check_result(ra, 3, "job a") == want_reference, "job a differs from the synchronous result");
    if (rb) CHECK(check_result(rb, 2, "job b") == want_model, "job b differs from the synchronous result");
    if (rc) CHECK(check_result(rc, 2, "job c") == want_model, "job c differs from the synchronous result");
    stdgen_result_destroy(rc);
    stdgen_result_destroy(ra);
    stdgen_result_destroy(rb);
    make_views();

    /* Cancel: the job stops at its next progress point and says so. */
    CHECK(stdgen_job_submit_reference(ctx, &rd, &job) == STDGEN_STATUS_OK && job, "submit to cancel");
    if (job) {
        seen sc = {0, 0, 0, 0, 0.0f};
        while (poll_once(job, &sc, "cancelled job") == STDGEN_JOB_QUEUED) sleep_ms(1);
        CHECK(stdgen_job_cancel(job) == STDGEN_STATUS_OK, "cancel");
        CHECK(stdgen_job_cancel(job) == STDGEN_STATUS_OK, "cancel twice");
        CHECK(stdgen_job_wait(job, STDGEN_WAIT_FOREVER) == STDGEN_STATUS_OK, "wait after cancel");
        CHECK(poll_once(job, &sc, "cancelled job") == STDGEN_JOB_CANCELLED, "state %u after cancel", sc.last_state);
        r = NULL;
        EXPECT_FAIL(stdgen_job_take_result(job, &r), STDGEN_STATUS_CANCELLED, "cancelled by stdgen_job_cancel");
        CHECK(r == NULL, "a cancelled job wrote *result");
        stdgen_job_destroy(job);
        job = NULL;
    }

    /* Wait with a timeout on a job that cannot be done yet (the network at a big grid): TIMEOUT. */
    stdgen_generate_desc slow = model_desc();
    slow.grid_x = slow.grid_y = 128;
    slow.grid_z = 192;
    CHECK(stdgen_job_submit_images(ctx, model, views, 6, &slow, &job) == STDGEN_STATUS_OK && job, "submit slow");
    if (job) {
        EXPECT_FAIL(stdgen_job_wait(job, 1), STDGEN_STATUS_TIMEOUT, "did not finish within 1 ms");
        /* Destroy while running, after the caller released the context and model the job uses. */
        seen sd = {0, 0, 0, 0, 0.0f};
        while (poll_once(job, &sd, "destroyed job") == STDGEN_JOB_QUEUED) sleep_ms(1);
    }
    /* Release another running job: returns at once; its thread ends by itself. */
    stdgen_job *released = NULL;
    CHECK(stdgen_job_submit_images(ctx, model, views, 6, &slow, &released) == STDGEN_STATUS_OK && released,
          "submit to release");
    double release_s = 0.0;
    if (released) {
        seen se = {0, 0, 0, 0, 0.0f};
        while (poll_once(released, &se, "released job") == STDGEN_JOB_QUEUED) sleep_ms(1);
        double tr = now_s();
        stdgen_job_release(released);
        release_s = now_s() - tr;
        CHECK(release_s < 0.05, "stdgen_job_release took %.1f ms", release_s * 1e3);
    }
    stdgen_job_release(NULL);
    stdgen_model_destroy(model);
    stdgen_context_destroy(ctx);
    double td = now_s();
    stdgen_job_destroy(job);
    double destroy_s = now_s() - td;
    /* Every job thread ends (the released one too) before the process exits: LeakSanitizer sees nothing. */
    uint32_t threads = 1;
    EXPECT_FAIL(stdgen_job_threads(NULL), STDGEN_STATUS_NULL_POINTER, "count");
    for (int i = 0; i < 60000 && threads != 0; i++) {
        CHECK(stdgen_job_threads(&threads) == STDGEN_STATUS_OK, "stdgen_job_threads");
        if (threads) sleep_ms(1);
    }
    CHECK(threads == 0, "%u job threads still running a minute after the last release", threads);

    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c jobs test: submit %.1f ms, %u polls (longest %.2f ms), %u polls saw both running, destroy-while-running "
           "%.0f ms, release-while-running %.2f ms, all checks passed\n",
           submit_s * 1e3, sa.polls, longest_poll * 1e3, both_running, destroy_s * 1e3, release_s * 1e3);
    return 0;
}
