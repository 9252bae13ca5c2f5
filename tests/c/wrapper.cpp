// include/stdgen.hpp from C++17: handles own and release their C handles (move-only; moves leave the source
// empty; move-assignment releases what it replaces, which LeakSanitizer checks), failures carry the status
// and message (as stdgen::error with exceptions, as expected<T>::ok() without), spans cover exactly the
// layer arrays (AddressSanitizer catches a read past them), copy-out and save_glb through the wrapper, a
// job polled to the end and one cancelled. Built by tests/c_abi.rs twice (with exceptions, and with
// -fno-exceptions -DSTDGEN_HPP_NO_EXCEPTIONS) with -std=c++17 -Wall -Wextra -Werror -pedantic and
// -fsanitize=address,undefined. Usage: wrapper OUT.glb
#include "stdgen.hpp"

#include "check.h"

#include <type_traits>
#include <vector>

static_assert(!std::is_copy_constructible_v<stdgen::context>, "handles are move-only");
static_assert(!std::is_copy_assignable_v<stdgen::result>, "handles are move-only");
static_assert(std::is_nothrow_move_constructible_v<stdgen::job>, "handles move without throwing");

static stdgen_generate_desc small() {
    stdgen_generate_desc d = stdgen::generate_desc();
    d.grid_x = d.grid_y = 32;
    d.grid_z = 48;
    return d;
}

int main(int argc, char **argv) {
    const char *glb = argc > 1 ? argv[1] : "wrapper.glb";
    // Failures: status, name, message.
    auto bad = stdgen::context::create(1000);
    CHECK(!bad.ok() && bad.get_status().code() == STDGEN_STATUS_NO_DEVICE, "device 1000: %s", bad.get_status().name());
    CHECK(bad.get_status().message().find("1000") != std::string::npos, "message '%s'",
          bad.get_status().message().c_str());
#ifndef STDGEN_HPP_NO_EXCEPTIONS
    bool thrown = false;
    try {
        stdgen::context::create(-7).value();
    } catch (const stdgen::error &e) {
        thrown = e.get_status().code() == STDGEN_STATUS_INVALID_ARGUMENT &&
                 std::string(e.what()).find("STDGEN_STATUS_INVALID_ARGUMENT: ") == 0 &&
                 std::string(e.what()).find("device_index -7") != std::string::npos;
    }
    CHECK(thrown, "value() on a failure did not throw stdgen::error with the status and message");
#endif
    auto made = stdgen::context::create(-1, STDGEN_CONTEXT_VALIDATION);
    CHECK(made.ok(), "context: %s", made.get_status().message().c_str());
    if (!made) return 1;
    stdgen::context ctx = std::move(made).value();

    // A job polled to the end; the result moved between owners.
    auto submitted = stdgen::job::submit_reference(ctx, small());
    CHECK(submitted.ok(), "submit");
    if (!submitted) return 1;
    stdgen::job job = std::move(submitted).value();
    stdgen_job_progress p = job.poll();
    while (p.state == STDGEN_JOB_QUEUED || p.state == STDGEN_JOB_RUNNING) p = job.poll();
    CHECK(p.state == STDGEN_JOB_DONE, "state %u", p.state);
    auto taken = job.take_result();
    CHECK(taken.ok(), "take");
    if (!taken) return 1;
    stdgen::result first = std::move(taken).value();
    stdgen::result r = std::move(first);
    CHECK(!first && r, "a moved-from handle is empty, the target owns it");
    CHECK(!job.take_result().ok() && job.take_result().get_status().code() == STDGEN_STATUS_NOT_READY, "second take");
    job.reset();
    CHECK(!job, "reset empties the handle");

    CHECK(r.layer_count() == 3, "%u layers", r.layer_count());
    check_result(r.get(), 3, "wrapper");
    uint64_t triangles = 0;
    for (uint32_t i = 0; i < r.layer_count(); i++) {
        auto lv = r.layer(i);
        CHECK(lv.ok(), "layer %u", i);
        if (!lv) continue;
        const stdgen::layer_view &v = lv.value();
        double sum = 0, csum = 0;
        for (float x : v.positions()) sum += x;
        for (std::size_t k = 0; k < v.normals().size(); k++) sum += v.normals()[k];
        for (float x : v.colors()) csum += x;
        uint32_t worst = 0;
        for (uint32_t ix : v.indices())
            if (ix > worst) worst = ix;
        CHECK(v.positions().size() == 3 * std::size_t(v.vertex_count()) && v.colors().size() == 4 * std::size_t(v.vertex_count()),
              "span sizes");
        CHECK(worst < v.vertex_count() && std::isfinite(sum) && csum > 0, "layer %s: index %u, sums %g %g", v.name(), worst,
              sum, csum);
        CHECK(v.uvs().empty(), "reference layers have no UVs");
        triangles += v.indices().size() / 3;

        // Copy-out through the wrapper: 16-bit indices where they fit, compared with the span.
        stdgen_copy_desc d = stdgen::copy_desc();
        d.index_format = STDGEN_INDEX_AUTO;
        auto sizes = r.copy_bounds(i, d);
        CHECK(sizes.ok(), "bounds");
        if (!sizes) continue;
        std::vector<unsigned char> idx(sizes.value().indices_bytes);
        d.indices.data = idx.data();
        d.indices.size = idx.size();
        CHECK(r.copy(i, d).ok(), "copy");
        uint32_t mismatches = 0;
        for (std::size_t k = 0; k < v.indices().size(); k++) {
            uint32_t got = 0;
            std::memcpy(&got, &idx[k * sizes.value().index_size], sizes.value().index_size);
            mismatches += got != v.indices()[k];
        }
        CHECK(mismatches == 0, "layer %u: %u copied indices differ", i, mismatches);
        d.indices.size = idx.size() - 1;
        stdgen::status s = r.copy(i, d);
        CHECK(s.code() == STDGEN_STATUS_BUFFER_TOO_SMALL && s.message().find("copy.indices.size") != std::string::npos,
              "short buffer: %s %s", s.name(), s.message().c_str());
    }
    CHECK(!r.layer(9).ok() && r.layer(9).get_status().code() == STDGEN_STATUS_INVALID_ARGUMENT, "layer 9");
    CHECK(r.save_glb(glb).ok(), "save %s", glb);
    CHECK(r.save_glb("").code() == STDGEN_STATUS_INVALID_ARGUMENT, "empty path");

    // A textured character: tangent / weld spans and texture views through the wrapper.
    {
        stdgen_generate_desc d = small();
        d.layers = STDGEN_LAYER_BODY;
        d.texture_size = 256;
        auto made = stdgen::job::submit_reference(ctx, d);
        CHECK(made.ok() && made.value().wait(), "textured job");
        if (made) {
            auto t = made.value().take_result();
            CHECK(t.ok(), "textured result: %s", t.get_status().message().c_str());
            if (t) {
                const stdgen::result &tr = t.value();
                // Base colour and normal map, then the iris, brow/lash and eye-mask textures when the face was found.
                CHECK(tr.texture_count() == 2 || tr.texture_count() == 5, "%u textures", tr.texture_count());
                const stdgen::layer_view v = tr.layer(0).value();
                CHECK(v.has_textures() && v.tangents().size() == 4 * std::size_t(v.vertex_count()) &&
                          v.weld().size() == v.vertex_count() && v.uvs().size() == 2 * std::size_t(v.vertex_count()),
                      "textured spans");
                double tsum = 0;
                for (float x : v.tangents()) tsum += x * x;
                CHECK(std::fabs(tsum - 2.0 * v.vertex_count()) < 1e-2 * v.vertex_count(), "tangents: |xyz|^2 + w^2 sum %g",
                      tsum);
                uint32_t worst = 0;
                for (uint32_t w : v.weld()) worst = w > worst ? w : worst;
                CHECK(worst < v.vertex_count(), "weld %u", worst);
                const uint32_t ids[2] = {v.base_color_texture(), v.normal_texture()};
                for (uint32_t id : ids) {
                    auto tv = tr.texture(id);
                    CHECK(tv.ok(), "texture %u", id);
                    if (!tv) continue;
                    const stdgen::texture_view &x = tv.value();
                    uint64_t sum = 0;
                    for (uint8_t b : x.pixels()) sum += b;
                    CHECK(x.width() == 256 && x.height() == 256 && x.pixels().size() == 256u * 1024u && x.layer() == 0 &&
                              x.format() == STDGEN_TEXTURE_FORMAT_RGBA8 && sum > 0,
                          "texture %u: %ux%u, %zu bytes", id, x.width(), x.height(), x.pixels().size());
                }
                CHECK(tr.texture(ids[0]).value().kind() == STDGEN_TEXTURE_BASE_COLOR &&
                          tr.texture(ids[1]).value().color_space() == STDGEN_COLOR_SPACE_LINEAR,
                      "kinds");
                const uint32_t past = tr.texture_count();
                auto none = tr.texture(past);
                const std::string want = "texture index " + std::to_string(past) + " out of range";
                CHECK(!none.ok() && none.get_status().code() == STDGEN_STATUS_INVALID_ARGUMENT &&
                          none.get_status().message().find(want) != std::string::npos,
                      "texture %u: %s", past, none.get_status().message().c_str());
            }
        }
    }
    // The untextured reference: no tangents, no weld, no texture indices.
    {
        const stdgen::layer_view v = r.layer(0).value();
        CHECK(!v.has_textures() && v.tangents().empty() && v.weld().empty() &&
                  v.base_color_texture() == STDGEN_NO_TEXTURE && r.texture_count() == 0,
              "untextured layer");
    }

    // Move-assignment releases the result it replaces (LeakSanitizer would report it otherwise).
    {
        auto again = stdgen::job::submit_reference(ctx, small());
        CHECK(again.ok() && again.value().wait(), "second job");
        if (again) r = again.value().take_result().value();
        CHECK(r && r.layer_count() == 3, "replaced result");
    }

    // A cancelled job, and one destroyed while it runs (end of scope).
    {
        auto c = stdgen::job::submit_reference(ctx, small());
        CHECK(c.ok(), "submit to cancel");
        if (c) {
            c.value().cancel();
            CHECK(c.value().wait(), "wait");
            auto none = c.value().take_result();
            CHECK(!none.ok() && none.get_status().code() == STDGEN_STATUS_CANCELLED, "cancelled: %s",
                  none.get_status().name());
        }
        auto d = stdgen::job::submit_reference(ctx, small());
        CHECK(d.ok() && !d.value().wait(0), "a job that cannot have finished in 0 ms");
    }
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("c++ wrapper test: %llu triangles, all checks passed\n", (unsigned long long)triangles);
    return 0;
}
