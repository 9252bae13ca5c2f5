// StdgenMeshBuilder.h: the engine-independent part of stdgen's Unreal plugin (and of the Godot 4
// GDExtension, which includes this file too). Plain C++17 on top of the stdgen C ABI (stdgen.h): no Unreal
// or Godot header, no exceptions (Unreal builds without them), so CI compiles it with
// `g++ -std=c++17 -Wall -Wextra -Werror -pedantic` and tests it against libstdgen
// (tools/engines/mesh_builder_test.cpp).
//
// What it does:
//   - copies one layer of a stdgen_result into plain std::vector buffers laid out as the engines' mesh
//     arrays want them: 3 floats per position/normal (FVector3f / Godot Vector3), 4 floats per colour
//     (FLinearColor / Godot Color, RGBA), int32 indices (TArray<int32> / PackedInt32Array);
//   - through the C ABI's copy-out, in the engine's frame and winding:
//       Unreal: STDGEN_FRAME_UNREAL (+Z up, centimetres, the character faces +X, +Y is its right;
//               left-handed) + STDGEN_WINDING_CW (Unreal's front faces are clockwise as seen from the front);
//       Godot:  STDGEN_FRAME_GODOT (= glTF: +Y up, metres, the character faces +Z = Vector3.MODEL_FRONT;
//               right-handed) + STDGEN_WINDING_CW (Godot's front faces are clockwise too);
//   - a non-blocking job wrapper (submit, poll once per frame, take the result).
#pragma once

#include "stdgen.h"

#include <cstdint>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

namespace stdgen_engine {

/// The engine whose frame and winding a copy is made in.
enum class Target {
    /// Unreal: Z up, cm, faces +X, left-handed; clockwise front faces.
    Unreal,
    /// Godot 4: Y up, m, faces +Z, right-handed; clockwise front faces.
    Godot,
};

/// The C ABI frame constant for `target`.
inline uint32_t frame_of(Target target) {
    return target == Target::Unreal ? STDGEN_FRAME_UNREAL : STDGEN_FRAME_GODOT;
}

/// The C ABI winding constant for `target`.
inline uint32_t winding_of(Target /*target*/) {
    return STDGEN_WINDING_CW;
}

/// "what failed: STDGEN_STATUS_X: the library's message" for a failed call.
inline std::string describe_failure(const char *what, stdgen_status status) {
    std::string s = what;
    s += ": ";
    s += stdgen_status_string(status);
    const char *msg = stdgen_last_error_message();
    if (msg != nullptr && msg[0] != '\0') {
        s += ": ";
        s += msg;
    }
    return s;
}

/// One layer in an engine's array layout.
struct MeshBuffers {
    /// Layer name ("body", "cloth", "hair", ...).
    std::string name;
    /// `STDGEN_LAYER_*` bit.
    uint32_t semantic = 0;
    /// 3 floats per vertex, in the target's frame and units.
    std::vector<float> positions;
    /// 3 floats per vertex, unit length (zero for a vertex no triangle uses), in the target's frame.
    std::vector<float> normals;
    /// 4 floats per vertex, RGBA in [0, 1] (linear, as stdgen computes them).
    std::vector<float> colors;
    /// 3 per triangle, in the target's winding.
    std::vector<int32_t> indices;

    size_t vertex_count() const { return positions.size() / 3; }
    size_t triangle_count() const { return indices.size() / 3; }
};

/// Copies layer `layer` of `result` into `out` for `target` (frame, winding, layout as above), with
/// `winding` overriding the target's winding when not UINT32_MAX (tests use it to build the wrong one).
/// Returns STDGEN_STATUS_OK, or the failing status with `*error` set (out is then left empty).
inline stdgen_status copy_layer(const stdgen_result *result, uint32_t layer, Target target, MeshBuffers &out,
                                std::string *error, uint32_t winding = UINT32_MAX) {
    out = MeshBuffers{};
    stdgen_layer_view view;
    std::memset(&view, 0, sizeof view);
    view.struct_size = sizeof view;
    stdgen_status st = stdgen_result_layer(result, layer, &view);
    if (st != STDGEN_STATUS_OK) {
        if (error != nullptr) *error = describe_failure("stdgen_result_layer", st);
        return st;
    }
    stdgen_copy_desc desc;
    std::memset(&desc, 0, sizeof desc);
    desc.struct_size = sizeof desc;
    desc.frame = frame_of(target);
    desc.winding = winding == UINT32_MAX ? winding_of(target) : winding;
    desc.index_format = STDGEN_INDEX_U32;
    desc.color_format = STDGEN_COLOR_F32X4;
    stdgen_copy_sizes sizes;
    std::memset(&sizes, 0, sizeof sizes);
    sizes.struct_size = sizeof sizes;
    st = stdgen_result_layer_copy_bounds(result, layer, &desc, &sizes);
    if (st != STDGEN_STATUS_OK) {
        if (error != nullptr) *error = describe_failure("stdgen_result_layer_copy_bounds", st);
        return st;
    }
    if (sizes.vertex_count > static_cast<uint32_t>(INT32_MAX)) {
        if (error != nullptr) {
            *error = "layer " + std::to_string(layer) + " has " + std::to_string(sizes.vertex_count) +
                     " vertices, more than int32 indices can address";
        }
        return STDGEN_STATUS_FORMAT_UNSUPPORTED;
    }
    MeshBuffers m;
    m.name = view.name != nullptr ? view.name : "";
    m.semantic = view.semantic;
    m.positions.resize(static_cast<size_t>(sizes.vertex_count) * 3);
    m.normals.resize(static_cast<size_t>(sizes.vertex_count) * 3);
    m.colors.resize(static_cast<size_t>(sizes.vertex_count) * 4);
    m.indices.resize(sizes.index_count);
    desc.positions.data = m.positions.data();
    desc.positions.size = m.positions.size() * sizeof(float);
    desc.normals.data = m.normals.data();
    desc.normals.size = m.normals.size() * sizeof(float);
    desc.colors.data = m.colors.data();
    desc.colors.size = m.colors.size() * sizeof(float);
    // u32 indices below INT32_MAX have the same bits as int32.
    desc.indices.data = m.indices.data();
    desc.indices.size = m.indices.size() * sizeof(int32_t);
    st = stdgen_result_layer_copy(result, layer, &desc);
    if (st != STDGEN_STATUS_OK) {
        if (error != nullptr) *error = describe_failure("stdgen_result_layer_copy", st);
        return st;
    }
    out = std::move(m);
    return STDGEN_STATUS_OK;
}

/// Copies every layer of `result` (empty layers included, as empty buffers). On failure `out` is empty.
inline stdgen_status copy_all_layers(const stdgen_result *result, Target target, std::vector<MeshBuffers> &out,
                                     std::string *error) {
    out.clear();
    uint32_t count = 0;
    stdgen_status st = stdgen_result_layer_count(result, &count);
    if (st != STDGEN_STATUS_OK) {
        if (error != nullptr) *error = describe_failure("stdgen_result_layer_count", st);
        return st;
    }
    std::vector<MeshBuffers> layers(count);
    for (uint32_t i = 0; i < count; ++i) {
        st = copy_layer(result, i, target, layers[i], error);
        if (st != STDGEN_STATUS_OK) return st;
    }
    out = std::move(layers);
    return STDGEN_STATUS_OK;
}

/// What one poll of a job saw.
struct JobState {
    /// `STDGEN_JOB_*` (0 before the first poll).
    uint32_t state = 0;
    /// `STDGEN_STAGE_*` of the last progress report (0 before the first).
    uint32_t stage = 0;
    /// Fraction of that stage, in [0, 1].
    float fraction = 0.0f;
    /// Whole-job fraction in [0, 1] for a progress bar (stages weighted equally).
    float overall = 0.0f;

    bool finished() const {
        return state == STDGEN_JOB_DONE || state == STDGEN_JOB_FAILED || state == STDGEN_JOB_CANCELLED;
    }
};

/// A stdgen job owned by one engine object: move-only; destroying it cancels and joins a running job.
class Job {
  public:
    Job() = default;
    Job(const Job &) = delete;
    Job &operator=(const Job &) = delete;
    Job(Job &&other) noexcept : job_(std::exchange(other.job_, nullptr)) {}
    Job &operator=(Job &&other) noexcept {
        if (this != &other) {
            reset();
            job_ = std::exchange(other.job_, nullptr);
        }
        return *this;
    }
    ~Job() { reset(); }

    /// Starts the reference character at grid `gx` x `gy` x `gz` (0s: the library's default) on a thread
    /// stdgen owns; returns at once.
    stdgen_status submit_reference(const stdgen_context *ctx, uint32_t gx, uint32_t gy, uint32_t gz,
                                   std::string *error) {
        reset();
        stdgen_generate_desc gd = grid_desc(gx, gy, gz);
        stdgen_status st = stdgen_job_submit_reference(ctx, &gd, &job_);
        if (st != STDGEN_STATUS_OK) {
            job_ = nullptr;
            if (error != nullptr) *error = describe_failure("stdgen_job_submit_reference", st);
        }
        return st;
    }

    /// Starts a generation from six views (`views[0..6]`, StdGEN camera order) with `model`; the pixels may
    /// be freed on return.
    stdgen_status submit_images(const stdgen_context *ctx, const stdgen_model *model, const stdgen_image *views,
                                uint32_t view_count, uint32_t gx, uint32_t gy, uint32_t gz, std::string *error) {
        reset();
        stdgen_generate_desc gd = grid_desc(gx, gy, gz);
        stdgen_status st = stdgen_job_submit_images(ctx, model, views, view_count, &gd, &job_);
        if (st != STDGEN_STATUS_OK) {
            job_ = nullptr;
            if (error != nullptr) *error = describe_failure("stdgen_job_submit_images", st);
        }
        return st;
    }

    bool active() const { return job_ != nullptr; }

    /// One non-blocking look at the job (call it once per frame).
    stdgen_status poll(JobState &state, std::string *error) const {
        if (job_ == nullptr) {
            if (error != nullptr) *error = "no job was submitted";
            return STDGEN_STATUS_NULL_POINTER;
        }
        stdgen_job_progress p;
        std::memset(&p, 0, sizeof p);
        p.struct_size = sizeof p;
        stdgen_status st = stdgen_job_poll(job_, &p);
        if (st != STDGEN_STATUS_OK) {
            if (error != nullptr) *error = describe_failure("stdgen_job_poll", st);
            return st;
        }
        state.state = p.state;
        state.stage = p.stage;
        state.fraction = p.fraction;
        // Stages run 1..STDGEN_STAGE_EXTRACT; a reference job starts at the proposal.
        float done = p.stage == 0 ? 0.0f : (static_cast<float>(p.stage - 1) + p.fraction);
        state.overall = p.state == STDGEN_JOB_DONE ? 1.0f : done / static_cast<float>(STDGEN_STAGE_EXTRACT);
        if (state.overall > 1.0f) state.overall = 1.0f;
        return STDGEN_STATUS_OK;
    }

    /// Asks a running job to stop (it reports STDGEN_JOB_CANCELLED at its next progress point).
    void cancel() const {
        if (job_ != nullptr) stdgen_job_cancel(job_);
    }

    /// The result of a finished job (the caller destroys it); a failed or cancelled job's status and
    /// message otherwise. The job is released either way once it has finished.
    stdgen_status take_result(stdgen_result **result, std::string *error) {
        if (job_ == nullptr) {
            if (error != nullptr) *error = "no job was submitted";
            return STDGEN_STATUS_NULL_POINTER;
        }
        stdgen_status st = stdgen_job_take_result(job_, result);
        if (st == STDGEN_STATUS_NOT_READY) {
            if (error != nullptr) *error = describe_failure("stdgen_job_take_result", st);
            return st;
        }
        if (st != STDGEN_STATUS_OK && error != nullptr) *error = describe_failure("generation", st);
        reset();
        return st;
    }

    /// Cancels (and joins) a running job and releases it.
    void reset() {
        if (job_ != nullptr) {
            stdgen_job_destroy(job_);
            job_ = nullptr;
        }
    }

  private:
    static stdgen_generate_desc grid_desc(uint32_t gx, uint32_t gy, uint32_t gz) {
        stdgen_generate_desc gd;
        std::memset(&gd, 0, sizeof gd);
        gd.struct_size = sizeof gd;
        gd.grid_x = gx;
        gd.grid_y = gy;
        gd.grid_z = gz;
        return gd;
    }

    stdgen_job *job_ = nullptr;
};

} // namespace stdgen_engine
