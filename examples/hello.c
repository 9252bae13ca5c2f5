/* stdgen in one file: create a context, generate the built-in reference character on a job while a loop
 * polls it (as a game would once per frame), copy a layer into your own buffers, save a GLB, clean up.
 *
 *   cc -std=c99 -Iinclude examples/hello.c -Ltarget/release -lstdgen -Wl,-rpath,target/release -o hello
 *   ./hello character.glb
 *
 * tests/c_abi.rs builds and runs it. */
#define _POSIX_C_SOURCE 200809L
#include "stdgen.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define TRY(call)                                                                                          \
    do {                                                                                                   \
        stdgen_status s_ = (call);                                                                         \
        if (s_ != STDGEN_STATUS_OK) {                                                                      \
            fprintf(stderr, "%s failed: %s: %s\n", #call, stdgen_status_string(s_), stdgen_last_error_message()); \
            exit(1);                                                                                       \
        }                                                                                                  \
    } while (0)

int main(int argc, char **argv) {
    const char *glb = argc > 1 ? argv[1] : "character.glb";

    stdgen_context_desc cd = {sizeof cd, STDGEN_ABI_VERSION, -1, 0};
    stdgen_context *ctx;
    TRY(stdgen_context_create(&cd, &ctx));

    /* A small grid, so this runs in seconds even on a CPU device. */
    stdgen_generate_desc gd;
    memset(&gd, 0, sizeof gd);
    gd.struct_size = sizeof gd;
    gd.grid_x = gd.grid_y = 64;
    gd.grid_z = 96;
    stdgen_job *job;
    TRY(stdgen_job_submit_reference(ctx, &gd, &job));

    static const char *stages[] = {"waiting", "network", "proposal", "field", "extraction"};
    stdgen_job_progress p;
    memset(&p, 0, sizeof p);
    p.struct_size = sizeof p;
    int frames = 0;
    do {
        TRY(stdgen_job_poll(job, &p));
        if (frames++ % 20 == 0) printf("frame %d: %s %3.0f%%\n", frames, stages[p.stage], 100.0 * p.fraction);
        struct timespec frame = {0, 16 * 1000000L}; /* your game's frame goes here */
        nanosleep(&frame, NULL);
    } while (p.state == STDGEN_JOB_QUEUED || p.state == STDGEN_JOB_RUNNING);
    stdgen_result *r;
    TRY(stdgen_job_take_result(job, &r));
    stdgen_job_destroy(job);

    /* Copy the first layer the way an engine uploads it: interleaved position + normal, 16-bit indices. */
    stdgen_copy_desc copy;
    memset(&copy, 0, sizeof copy);
    copy.struct_size = sizeof copy;
    copy.index_format = STDGEN_INDEX_AUTO;
    copy.positions.stride = copy.normals.stride = 24;
    stdgen_copy_sizes sizes;
    memset(&sizes, 0, sizeof sizes);
    sizes.struct_size = sizeof sizes;
    TRY(stdgen_result_layer_copy_bounds(r, 0, &copy, &sizes));
    float *vertices = malloc((size_t)sizes.vertex_count * 24);
    void *indices = malloc(sizes.indices_bytes);
    copy.positions.data = vertices;
    copy.positions.size = sizes.positions_bytes;
    copy.normals.data = vertices + 3;
    copy.normals.size = sizes.normals_bytes;
    copy.indices.data = indices;
    copy.indices.size = sizes.indices_bytes;
    TRY(stdgen_result_layer_copy(r, 0, &copy));
    stdgen_layer_view v;
    memset(&v, 0, sizeof v);
    v.struct_size = sizeof v;
    TRY(stdgen_result_layer(r, 0, &v));
    printf("layer '%s': %u vertices, %u triangles, %u-bit indices, first vertex (%.3f, %.3f, %.3f)\n", v.name,
           sizes.vertex_count, sizes.index_count / 3, 8 * sizes.index_size, vertices[0], vertices[1], vertices[2]);
    free(vertices);
    free(indices);

    TRY(stdgen_result_save_glb(r, glb));
    printf("saved %s after %d frames\n", glb, frames);
    stdgen_result_destroy(r);
    stdgen_context_destroy(ctx);
    return 0;
}
