// Tests the engine-independent part of the Unreal plugin and the Godot 4 extension
// (unreal_sample/Source/StdgenRuntime/Public/StdgenMeshBuilder.h) against the freshly built libstdgen:
// generates the reference character on a job polled as a game loop would, copies every layer for Unreal and
// for Godot, and checks counts, the frame mapping, the character's up / height / facing, and the winding
// under each engine's rule. tools/engines/run.sh builds it with
// g++ -std=c++17 -Wall -Wextra -Werror -pedantic -fsanitize=address,undefined and runs it.
//
// Usage: mesh_builder_test [GXxGYxGZ]   (default 64x64x96)
#include "StdgenMeshBuilder.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

using stdgen_engine::MeshBuffers;
using stdgen_engine::Target;

static int g_failures = 0;

#define CHECK(cond, ...)                                                                                   \
    do {                                                                                                   \
        if (!(cond)) {                                                                                     \
            std::fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                          \
            std::fprintf(stderr, __VA_ARGS__);                                                             \
            std::fprintf(stderr, "\n");                                                                    \
            ++g_failures;                                                                                  \
        }                                                                                                  \
    } while (0)

namespace {

struct V3 {
    double x, y, z;
};
V3 sub(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
V3 add(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
V3 neg(V3 a) { return {-a.x, -a.y, -a.z}; }
double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
double len(V3 a) { return std::sqrt(dot(a, a)); }
V3 scale(V3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
V3 at(const std::vector<float> &v, size_t i) { return {v[3 * i], v[3 * i + 1], v[3 * i + 2]}; }

enum class Hand { Left, Right };

// How many of a mesh's triangles look clockwise to a camera in front of them (looking against the
// triangle's mean vertex normal), with the camera's screen axes built the way the engine builds them:
//   Unreal is left-handed: a camera's right x up = forward (X forward, Y right, Z up);
//   Godot is right-handed: a camera's right x up = -forward (it looks down -Z, X right, Y up).
// Screen coordinates are (p . right, p . up) with up drawn upwards; clockwise = negative signed area.
// Triangles without area or without a usable normal are not counted.
struct WindingCount {
    size_t clockwise = 0;
    size_t counted = 0;
    double fraction() const { return counted == 0 ? 0.0 : static_cast<double>(clockwise) / counted; }
};

WindingCount clockwise_from_front(const MeshBuffers &m, Hand hand) {
    WindingCount w;
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const size_t i0 = static_cast<size_t>(m.indices[3 * t]);
        const size_t i1 = static_cast<size_t>(m.indices[3 * t + 1]);
        const size_t i2 = static_cast<size_t>(m.indices[3 * t + 2]);
        const V3 a = at(m.positions, i0), b = at(m.positions, i1), c = at(m.positions, i2);
        const V3 n = add(add(at(m.normals, i0), at(m.normals, i1)), at(m.normals, i2));
        const double nl = len(n);
        const double area2 = len(cross(sub(b, a), sub(c, a)));
        if (nl < 1e-3 || area2 < 1e-12 * std::max(1.0, dot(sub(b, a), sub(b, a)))) continue;
        const V3 forward = neg(scale(n, 1.0 / nl));
        const V3 hint = std::fabs(forward.z) < 0.9 ? V3{0, 0, 1} : V3{1, 0, 0};
        V3 right = cross(hint, forward);
        right = scale(right, 1.0 / len(right));
        const V3 up = hand == Hand::Left ? cross(forward, right) : cross(right, forward);
        auto screen = [&](V3 p) { return std::pair<double, double>(dot(p, right), dot(p, up)); };
        const auto sa = screen(a), sb = screen(b), sc = screen(c);
        const double signed_area = (sb.first - sa.first) * (sc.second - sa.second) -
                                   (sb.second - sa.second) * (sc.first - sa.first);
        ++w.counted;
        if (signed_area < 0) ++w.clockwise;
    }
    return w;
}

struct Stats {
    V3 mean{0, 0, 0};
    V3 lo{1e30, 1e30, 1e30};
    V3 hi{-1e30, -1e30, -1e30};
};

Stats stats_of(const std::vector<float> &p) {
    Stats s;
    const size_t n = p.size() / 3;
    for (size_t i = 0; i < n; ++i) {
        const V3 v = at(p, i);
        s.mean = add(s.mean, v);
        s.lo = {std::min(s.lo.x, v.x), std::min(s.lo.y, v.y), std::min(s.lo.z, v.z)};
        s.hi = {std::max(s.hi.x, v.x), std::max(s.hi.y, v.y), std::max(s.hi.z, v.z)};
    }
    if (n > 0) s.mean = scale(s.mean, 1.0 / static_cast<double>(n));
    return s;
}

double axis(V3 v, int a) { return a == 0 ? v.x : (a == 1 ? v.y : v.z); }

// The mean of the vertices within `band` of the lowest along `up`: the soles, whose toes point forward.
V3 sole_mean(const std::vector<float> &p, int up, double lowest, double band) {
    V3 m{0, 0, 0};
    size_t n = 0;
    for (size_t i = 0; i < p.size() / 3; ++i) {
        const V3 v = at(p, i);
        if (axis(v, up) < lowest + band) {
            m = add(m, v);
            ++n;
        }
    }
    return n == 0 ? m : scale(m, 1.0 / static_cast<double>(n));
}

const MeshBuffers *find(const std::vector<MeshBuffers> &layers, uint32_t semantic) {
    for (const auto &l : layers)
        if (l.semantic == semantic) return &l;
    return nullptr;
}

// The frame checks one engine's copy must pass: `up` and `front` are axis indices, `unit` is metres per
// unit (0.01 for centimetres). Measured numbers are printed.
void check_frame(const char *engine, const std::vector<MeshBuffers> &layers, int up, int front, int side,
                 double unit) {
    const MeshBuffers *body = find(layers, STDGEN_LAYER_BODY);
    const MeshBuffers *hair = find(layers, STDGEN_LAYER_HAIR);
    CHECK(body != nullptr && body->vertex_count() > 100, "%s: no body layer", engine);
    CHECK(hair != nullptr && hair->vertex_count() > 100, "%s: no hair layer", engine);
    if (body == nullptr || hair == nullptr) return;
    const Stats b = stats_of(body->positions);
    const Stats h = stats_of(hair->positions);
    // The reference figure is 1.72 m from the soles to the crown of the body (1.83 m to the ahoge's tip).
    const double height_m = (axis(b.hi, up) - axis(b.lo, up)) * unit;
    std::printf("%s: body height %.3f m along axis %d; hair mean %.3f m above the body's mean\n", engine, height_m,
                up, (axis(h.mean, up) - axis(b.mean, up)) * unit);
    CHECK(height_m > 1.62 && height_m < 1.80, "%s: body height %.3f m, want 1.72 m +- 0.08", engine, height_m);
    CHECK((axis(h.mean, up) - axis(b.mean, up)) * unit > 0.4, "%s: hair is not above the body along axis %d",
          engine, up);
    const double hair_top = axis(h.hi, up), body_top = axis(b.hi, up);
    CHECK(hair_top > body_top, "%s: the hair's top %.3f is below the body's top %.3f (up is not axis %d)", engine,
          hair_top, body_top, up);
    // Facing: the toes point forward (toe tips 12 cm in front of the ankles, heels 4 cm behind), so the
    // soles' mean lies in front of the body's mean, and not to a side (the figure is left-right symmetric).
    const V3 s = sole_mean(body->positions, up, axis(b.lo, up), 0.04 / unit);
    const double ahead = (axis(s, front) - axis(b.mean, front)) * unit;
    const double aside = (axis(s, side) - axis(b.mean, side)) * unit;
    std::printf("%s: the soles' mean is %.3f m ahead (axis %d) and %.3f m aside (axis %d) of the body's mean\n",
                engine, ahead, front, aside, side);
    CHECK(ahead > 0.02, "%s: soles %.3f m ahead along axis %d, want > 0.02 (the character faces that axis)", engine,
          ahead, front);
    CHECK(std::fabs(aside) < 0.01, "%s: soles %.3f m aside along axis %d, want |.| < 0.01", engine, aside, side);
}

// Validation-layer messages reach stdgen's log callback as warnings ("vulkan validation ..."): each fails.
std::atomic<int> g_validation_messages{0};

void log_to_stderr(void *, uint32_t level, const char *message) {
    if (std::strncmp(message, "vulkan validation", 17) == 0) ++g_validation_messages;
    if (level <= STDGEN_LOG_WARN) std::fprintf(stderr, "stdgen log %u: %s\n", level, message);
}

bool parse_grid(const char *s, uint32_t g[3]) {
    unsigned a = 0, b = 0, c = 0;
    char tail = 0;
    if (std::sscanf(s, "%ux%ux%u%c", &a, &b, &c, &tail) != 3) return false;
    g[0] = a;
    g[1] = b;
    g[2] = c;
    return true;
}

} // namespace

// The game asset (textures 512): UVs and tangents of every layer in both engines' frames, every texture in
// both channel orders against the C ABI's view, and the gaze offset.
static void check_baked(stdgen_context *ctx, const uint32_t grid[3]) {
    stdgen_engine::Job job;
    std::string err;
    stdgen_status st = job.submit_reference(ctx, grid[0], grid[1], grid[2], &err, 512);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    if (st != STDGEN_STATUS_OK) return;
    stdgen_engine::JobState js;
    do {
        std::this_thread::sleep_for(std::chrono::milliseconds(16));
        st = job.poll(js, &err);
    } while (st == STDGEN_STATUS_OK && !js.finished());
    stdgen_result *result = nullptr;
    st = job.take_result(&result, &err);
    CHECK(st == STDGEN_STATUS_OK, "textured job: %s", err.c_str());
    if (st != STDGEN_STATUS_OK) return;

    uint32_t count = 0;
    stdgen_result_layer_count(result, &count);
    std::vector<MeshBuffers> ue, gd;
    CHECK(stdgen_engine::copy_all_layers(result, Target::Unreal, ue, &err) == STDGEN_STATUS_OK, "%s", err.c_str());
    CHECK(stdgen_engine::copy_all_layers(result, Target::Godot, gd, &err) == STDGEN_STATUS_OK, "%s", err.c_str());
    for (uint32_t i = 0; i < count && i < ue.size() && i < gd.size(); ++i) {
        stdgen_layer_view v;
        std::memset(&v, 0, sizeof v);
        v.struct_size = sizeof v;
        stdgen_result_layer(result, i, &v);
        const MeshBuffers &u = ue[i], &g = gd[i];
        const size_t n = v.vertex_count;
        CHECK(v.has_textures && u.uvs.size() == 2 * n && g.uvs.size() == 2 * n && u.tangents.size() == 4 * n &&
                  g.tangents.size() == 4 * n,
              "layer %s: %zu / %zu UVs, %zu / %zu tangents for %zu vertices", v.name, u.uvs.size(), g.uvs.size(),
              u.tangents.size(), g.tangents.size(), n);
        if (u.tangents.size() != 4 * n || g.tangents.size() != 4 * n || u.uvs.size() != 2 * n) continue;
        size_t bad_uv = 0, bad_godot = 0, bad_unreal = 0;
        for (size_t k = 0; k < n; ++k) {
            for (int c = 0; c < 2; ++c)
                if (u.uvs[2 * k + c] != v.uvs[2 * k + c] || g.uvs[2 * k + c] != v.uvs[2 * k + c]) ++bad_uv;
            const float *t = v.tangents + 4 * k;
            for (int c = 0; c < 4; ++c)
                if (std::fabs(g.tangents[4 * k + c] - t[c]) > 1e-6f) ++bad_godot;
            // Unreal: xyz as normals map, (z, -x, y); w negated (the mapping mirrors).
            const float want[4] = {t[2], -t[0], t[1], -t[3]};
            for (int c = 0; c < 4; ++c)
                if (std::fabs(u.tangents[4 * k + c] - want[c]) > 1e-6f) ++bad_unreal;
        }
        CHECK(bad_uv == 0, "layer %s: %zu UV components differ from the view's", v.name, bad_uv);
        CHECK(bad_godot == 0, "layer %s: %zu Godot tangent components differ from glTF's", v.name, bad_godot);
        CHECK(bad_unreal == 0, "layer %s: %zu Unreal tangent components are not (z, -x, y, -w)", v.name, bad_unreal);
        CHECK(u.base_color_texture == v.base_color_texture && u.normal_texture == v.normal_texture,
              "layer %s: texture indices", v.name);
    }

    uint32_t textures = 0;
    stdgen_result_texture_count(result, &textures);
    CHECK(textures >= 2 * count, "%u textures for %u baked layers", textures, count);
    for (uint32_t i = 0; i < textures; ++i) {
        stdgen_texture_view t;
        std::memset(&t, 0, sizeof t);
        t.struct_size = sizeof t;
        stdgen_result_texture(result, i, &t);
        stdgen_engine::TextureBuffer rgba, bgra;
        CHECK(stdgen_engine::copy_texture(result, i, stdgen_engine::texel_order_of(Target::Godot), rgba, &err) ==
                  STDGEN_STATUS_OK,
              "%s", err.c_str());
        CHECK(stdgen_engine::copy_texture(result, i, stdgen_engine::texel_order_of(Target::Unreal), bgra, &err) ==
                  STDGEN_STATUS_OK,
              "%s", err.c_str());
        const size_t texels = static_cast<size_t>(t.width) * t.height;
        if (rgba.texels.size() != 4 * texels || bgra.texels.size() != 4 * texels) {
            CHECK(false, "texture %u: %zu / %zu bytes for %zu texels", i, rgba.texels.size(), bgra.texels.size(), texels);
            continue;
        }
        size_t bad = 0;
        const uint32_t ch = t.format == STDGEN_TEXTURE_FORMAT_RGBA8 ? 4 : 1;
        for (uint32_t y = 0; y < t.height; ++y) {
            for (uint32_t x = 0; x < t.width; ++x) {
                const uint8_t *px = t.pixels + static_cast<size_t>(t.row_stride) * y + ch * static_cast<size_t>(x);
                const uint8_t want[4] = {px[0], ch == 4 ? px[1] : px[0], ch == 4 ? px[2] : px[0],
                                         ch == 4 ? px[3] : static_cast<uint8_t>(255)};
                const uint8_t *r = &rgba.texels[4 * (static_cast<size_t>(t.width) * y + x)];
                const uint8_t *b = &bgra.texels[4 * (static_cast<size_t>(t.width) * y + x)];
                if (r[0] != want[0] || r[1] != want[1] || r[2] != want[2] || r[3] != want[3] || b[0] != want[2] ||
                    b[1] != want[1] || b[2] != want[0] || b[3] != want[3])
                    ++bad;
            }
        }
        CHECK(bad == 0, "texture %u (kind %u): %zu texels differ from the view", i, t.kind, bad);
        // Colour (sRGB): base colour, iris, brow/lash; data (linear): the normal map, the R8 eye mask.
        const bool colour = t.kind == STDGEN_TEXTURE_BASE_COLOR || t.kind == STDGEN_TEXTURE_IRIS ||
                            t.kind == STDGEN_TEXTURE_BROW_LASH;
        CHECK(rgba.srgb == (t.color_space == STDGEN_COLOR_SPACE_SRGB) && (!colour || rgba.srgb) &&
                  (colour || !rgba.srgb),
              "texture %u (kind %u): srgb %d", i, t.kind, rgba.srgb ? 1 : 0);
    }
    std::printf("baked: %u layers with UVs and tangents, %u textures copied as RGBA and BGRA\n", count, textures);

    // The face: a look to the side moves the iris in u only, opposite ways for opposite looks.
    float left[2] = {0, 0}, right[2] = {0, 0};
    st = stdgen_engine::gaze_offset(result, 20.0f, 0.0f, left, &err);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    st = stdgen_engine::gaze_offset(result, -20.0f, 0.0f, right, &err);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    std::printf("gaze: yaw +20 -> (%.5f, %.5f), yaw -20 -> (%.5f, %.5f)\n", left[0], left[1], right[0], right[1]);
    CHECK(left[0] * right[0] < 0 && left[1] == 0 && right[1] == 0, "yaw offsets (%g, %g) and (%g, %g)", left[0],
          left[1], right[0], right[1]);
    stdgen_result_destroy(result);
}

int main(int argc, char **argv) {
    uint32_t grid[3] = {64, 64, 96};
    if (argc > 1 && !parse_grid(argv[1], grid)) {
        std::fprintf(stderr, "mesh_builder_test: grid '%s' is not GXxGYxGZ (e.g. 64x64x96)\n", argv[1]);
        return 2;
    }
    stdgen_context_desc cd;
    std::memset(&cd, 0, sizeof cd);
    cd.struct_size = sizeof cd;
    cd.abi_version = STDGEN_ABI_VERSION;
    cd.device_index = -1;
    // The Khronos validation layer on (as every GPU test here runs); its messages fail the test.
    cd.flags = STDGEN_CONTEXT_VALIDATION;
    stdgen_set_log_callback(log_to_stderr, nullptr, STDGEN_LOG_WARN);
    stdgen_context *ctx = nullptr;
    stdgen_status st = stdgen_context_create(&cd, &ctx);
    if (st != STDGEN_STATUS_OK) {
        std::fprintf(stderr, "%s\n", stdgen_engine::describe_failure("stdgen_context_create", st).c_str());
        return 1;
    }

    // Bad input: the error names the offending value, nothing is started.
    {
        stdgen_engine::Job bad;
        std::string err;
        st = bad.submit_reference(ctx, 1, 64, 96, &err);
        std::printf("refused as expected: %s\n", err.c_str());
        CHECK(st == STDGEN_STATUS_INVALID_ARGUMENT, "grid 1x64x96 gave %s", stdgen_status_string(st));
        CHECK(err.find("x = 1") != std::string::npos, "the error does not name x = 1: %s", err.c_str());
        CHECK(!bad.active(), "a refused submit left a job");
    }

    // The game loop: one poll per 16 ms frame; a poll must never block on the work.
    stdgen_engine::Job job;
    std::string err;
    const auto t0 = std::chrono::steady_clock::now();
    st = job.submit_reference(ctx, grid[0], grid[1], grid[2], &err);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    if (st != STDGEN_STATUS_OK) return 1;
    const double submit_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    stdgen_engine::JobState js;
    int frames = 0, frames_running = 0;
    double worst_poll_ms = 0, last_overall = 0;
    bool monotonic = true;
    do {
        const auto p0 = std::chrono::steady_clock::now();
        st = job.poll(js, &err);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - p0).count();
        worst_poll_ms = std::max(worst_poll_ms, ms);
        CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
        if (st != STDGEN_STATUS_OK) return 1;
        if (js.overall + 1e-6 < last_overall) monotonic = false;
        last_overall = js.overall;
        ++frames;
        if (!js.finished()) {
            ++frames_running;
            std::this_thread::sleep_for(std::chrono::milliseconds(16));
        }
    } while (!js.finished() && frames < 100000);
    const double gen_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("job: grid %ux%ux%u, submit %.1f ms, %d frames (%d while running) in %.2f s, slowest poll %.3f ms\n",
                grid[0], grid[1], grid[2], submit_ms, frames, frames_running, gen_s, worst_poll_ms);
    CHECK(js.state == STDGEN_JOB_DONE, "job ended in state %u", js.state);
    CHECK(frames_running >= 3, "only %d frames ran during the generation", frames_running);
    CHECK(submit_ms < 250.0, "submit took %.1f ms (it must return at once)", submit_ms);
    CHECK(worst_poll_ms < 20.0, "a poll took %.3f ms (it must not block)", worst_poll_ms);
    CHECK(monotonic, "the overall fraction went backwards");
    stdgen_result *result = nullptr;
    st = job.take_result(&result, &err);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    if (st != STDGEN_STATUS_OK) return 1;
    CHECK(!job.active(), "the job was not released after take_result");

    uint32_t count = 0;
    stdgen_result_layer_count(result, &count);
    std::vector<MeshBuffers> ue, gd;
    st = stdgen_engine::copy_all_layers(result, Target::Unreal, ue, &err);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    st = stdgen_engine::copy_all_layers(result, Target::Godot, gd, &err);
    CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
    CHECK(ue.size() == count && gd.size() == count && count == 3, "layers: %u, unreal %zu, godot %zu", count,
          ue.size(), gd.size());
    if (ue.size() != count || gd.size() != count) return 1;

    // Counts, index range and the exact mapping from the glTF layer view.
    for (uint32_t i = 0; i < count; ++i) {
        stdgen_layer_view v;
        std::memset(&v, 0, sizeof v);
        v.struct_size = sizeof v;
        stdgen_result_layer(result, i, &v);
        const MeshBuffers &u = ue[i], &g = gd[i];
        CHECK(u.name == v.name && g.name == v.name, "layer %u name", i);
        CHECK(u.vertex_count() == v.vertex_count && g.vertex_count() == v.vertex_count,
              "layer %s: %zu / %zu vertices, view %u", v.name, u.vertex_count(), g.vertex_count(), v.vertex_count);
        CHECK(u.indices.size() == v.index_count && g.indices.size() == v.index_count, "layer %s: index counts",
              v.name);
        CHECK(u.colors.size() == 4 * static_cast<size_t>(v.vertex_count), "layer %s: colour count", v.name);
        if (u.vertex_count() != v.vertex_count || u.indices.size() != v.index_count) continue;
        size_t bad_pos = 0, bad_nrm = 0, bad_col = 0, bad_idx = 0, bad_godot = 0;
        for (size_t k = 0; k < v.vertex_count; ++k) {
            const V3 p = at(std::vector<float>(v.positions + 3 * k, v.positions + 3 * k + 3), 0);
            const V3 n = at(std::vector<float>(v.normals + 3 * k, v.normals + 3 * k + 3), 0);
            // Unreal: (x, y, z) m -> (100 z, -100 x, 100 y) cm; normals (z, -x, y).
            const V3 want_p{100 * p.z, -100 * p.x, 100 * p.y}, want_n{n.z, -n.x, n.y};
            if (len(sub(at(u.positions, k), want_p)) > 1e-3) ++bad_pos;
            if (len(sub(at(u.normals, k), want_n)) > 1e-6) ++bad_nrm;
            // Godot: glTF's frame as it is.
            if (len(sub(at(g.positions, k), p)) > 1e-6 || len(sub(at(g.normals, k), n)) > 1e-6) ++bad_godot;
            for (int c = 0; c < 4; ++c)
                if (u.colors[4 * k + c] != v.colors[4 * k + c] || g.colors[4 * k + c] != v.colors[4 * k + c]) ++bad_col;
        }
        for (size_t t = 0; t < v.index_count / 3; ++t) {
            // Clockwise = each triangle (a, b, c) of the view as (a, c, b).
            const uint32_t *src = v.indices + 3 * t;
            for (const MeshBuffers *m : {&u, &g}) {
                const int32_t *dst = m->indices.data() + 3 * t;
                if (static_cast<uint32_t>(dst[0]) != src[0] || static_cast<uint32_t>(dst[1]) != src[2] ||
                    static_cast<uint32_t>(dst[2]) != src[1] || dst[0] < 0 ||
                    static_cast<uint32_t>(dst[0]) >= v.vertex_count)
                    ++bad_idx;
            }
        }
        std::printf("layer %s: %u vertices, %u triangles\n", v.name, v.vertex_count, v.index_count / 3);
        CHECK(bad_pos == 0, "layer %s: %zu Unreal positions are not (100 z, -100 x, 100 y)", v.name, bad_pos);
        CHECK(bad_nrm == 0, "layer %s: %zu Unreal normals are not (z, -x, y)", v.name, bad_nrm);
        CHECK(bad_godot == 0, "layer %s: %zu Godot vertices differ from glTF's", v.name, bad_godot);
        CHECK(bad_col == 0, "layer %s: %zu colour components differ", v.name, bad_col);
        CHECK(bad_idx == 0, "layer %s: %zu triangles are not the view's reversed", v.name, bad_idx);
    }

    // The character in each engine's frame: Unreal Z up (axis 2), faces +X (axis 0), Y to the side, cm;
    // Godot Y up (axis 1), faces +Z (axis 2), X to the side, m.
    check_frame("unreal", ue, 2, 0, 1, 0.01);
    check_frame("godot", gd, 1, 2, 0, 1.0);

    // Winding under each engine's rule, and a control: the same copy in glTF's counter-clockwise winding
    // must fail the same rule.
    for (uint32_t i = 0; i < count; ++i) {
        const WindingCount wu = clockwise_from_front(ue[i], Hand::Left);
        const WindingCount wg = clockwise_from_front(gd[i], Hand::Right);
        MeshBuffers ue_ccw;
        st = stdgen_engine::copy_layer(result, i, Target::Unreal, ue_ccw, &err, STDGEN_WINDING_CCW);
        CHECK(st == STDGEN_STATUS_OK, "%s", err.c_str());
        const WindingCount wc = clockwise_from_front(ue_ccw, Hand::Left);
        std::printf("layer %s: clockwise seen from the front: unreal %.4f, godot %.4f (of %zu); unreal left in "
                    "glTF's winding %.4f\n",
                    ue[i].name.c_str(), wu.fraction(), wg.fraction(), wu.counted, wc.fraction());
        CHECK(wu.counted > 100 && wu.fraction() > 0.99, "layer %s: unreal clockwise fraction %.4f, want > 0.99",
              ue[i].name.c_str(), wu.fraction());
        CHECK(wg.counted > 100 && wg.fraction() > 0.99, "layer %s: godot clockwise fraction %.4f, want > 0.99",
              gd[i].name.c_str(), wg.fraction());
        CHECK(wc.fraction() < 0.01, "layer %s: the unconverted winding passed (%.4f)", ue[i].name.c_str(),
              wc.fraction());
    }

    // A layer index out of range is refused by name, and the buffers stay empty.
    MeshBuffers none;
    st = stdgen_engine::copy_layer(result, count, Target::Unreal, none, &err);
    std::printf("refused as expected: %s\n", err.c_str());
    CHECK(st == STDGEN_STATUS_INVALID_ARGUMENT, "layer %u gave %s", count, stdgen_status_string(st));
    CHECK(err.find(std::to_string(count)) != std::string::npos, "the error does not name layer %u: %s", count,
          err.c_str());
    CHECK(none.vertex_count() == 0 && none.indices.empty(), "a failed copy left data");

    // Without textures there is no gaze contract: refused with the library's reason.
    {
        float off[2] = {0, 0};
        st = stdgen_engine::gaze_offset(result, 20.0f, 0.0f, off, &err);
        std::printf("refused as expected: %s\n", err.c_str());
        CHECK(st != STDGEN_STATUS_OK, "gaze_offset on a result without textures succeeded");
    }
    stdgen_result_destroy(result);

    check_baked(ctx, grid);

    stdgen_context_destroy(ctx);
    CHECK(g_validation_messages.load() == 0, "%d Vulkan validation messages (above)", g_validation_messages.load());
    stdgen_set_log_callback(nullptr, nullptr, STDGEN_LOG_WARN);
    if (g_failures != 0) {
        std::printf("STDGEN_ENGINES_MESH_BUILDER_TEST: FAIL (%d checks)\n", g_failures);
        return 1;
    }
    std::printf("STDGEN_ENGINES_MESH_BUILDER_TEST: PASS\n");
    return 0;
}
