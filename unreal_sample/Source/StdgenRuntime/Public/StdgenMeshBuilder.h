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
//   - UVs and tangents of baked layers (tangents in the engine's frame; Unreal's mirrored frame negates w),
//     and the baked textures as tightly packed 8-bit texels in the engine's channel order (Unreal's
//     PF_B8G8R8A8: BGRA; Godot's Image::FORMAT_RGBA8: RGBA);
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
    /// 2 floats per vertex ((0, 0) = the texture's top-left texel row, as Unreal and Godot both sample), or
    /// empty when the layer has no UV atlas.
    std::vector<float> uvs;
    /// 4 floats per vertex (xyz in the target's frame, bitangent sign w for the target's handedness), or
    /// empty when the layer has no baked textures.
    std::vector<float> tangents;
    /// `stdgen_result_texture` indices of the base colour texture and normal map (UINT32_MAX: none).
    uint32_t base_color_texture = UINT32_MAX;
    uint32_t normal_texture = UINT32_MAX;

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
    if (sizes.has_uvs) {
        m.uvs.resize(static_cast<size_t>(sizes.vertex_count) * 2);
        desc.uvs.data = m.uvs.data();
        desc.uvs.size = m.uvs.size() * sizeof(float);
    }
    if (sizes.has_tangents) {
        m.tangents.resize(static_cast<size_t>(sizes.vertex_count) * 4);
        desc.tangents.data = m.tangents.data();
        desc.tangents.size = m.tangents.size() * sizeof(float);
    }
    if (view.has_textures) {
        m.base_color_texture = view.base_color_texture;
        m.normal_texture = view.normal_texture;
    }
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

/// Channel order of a copied texture.
enum class TexelOrder {
    /// R, G, B, A bytes (Godot's Image::FORMAT_RGBA8, glTF's PNGs).
    RGBA,
    /// B, G, R, A bytes (Unreal's PF_B8G8R8A8, the format UTexture2D::CreateTransient takes by default).
    BGRA,
};

/// The channel order `target`'s textures are made in.
inline TexelOrder texel_order_of(Target target) {
    return target == Target::Unreal ? TexelOrder::BGRA : TexelOrder::RGBA;
}

/// One texture of a result, as an engine's 8-bit texture wants it.
struct TextureBuffer {
    uint32_t width = 0;
    uint32_t height = 0;
    /// `STDGEN_TEXTURE_*` (base colour, normal map, iris, brow/lash, ...).
    uint32_t kind = 0;
    /// Index of the layer it belongs to.
    uint32_t layer = 0;
    /// True for sRGB-encoded colour (create the engine texture as sRGB), false for linear data (normal maps).
    bool srgb = false;
    /// `width * height * 4` bytes, rows top to bottom, tightly packed, in the requested channel order. A
    /// one-channel (R8) texture is widened to (r, r, r, 255).
    std::vector<uint8_t> texels;
};

/// Copies texture `index` of `result` into `out` in channel order `order`. Returns STDGEN_STATUS_OK, or the
/// failing status with `*error` set (out is then left empty).
inline stdgen_status copy_texture(const stdgen_result *result, uint32_t index, TexelOrder order, TextureBuffer &out,
                                  std::string *error) {
    out = TextureBuffer{};
    stdgen_texture_view t;
    std::memset(&t, 0, sizeof t);
    t.struct_size = sizeof t;
    stdgen_status st = stdgen_result_texture(result, index, &t);
    if (st != STDGEN_STATUS_OK) {
        if (error != nullptr) *error = describe_failure("stdgen_result_texture", st);
        return st;
    }
    const uint32_t channels = t.format == STDGEN_TEXTURE_FORMAT_RGBA8 ? 4 : t.format == STDGEN_TEXTURE_FORMAT_R8 ? 1 : 0;
    if (channels == 0 || t.row_stride < t.width * channels || t.pixels == nullptr) {
        if (error != nullptr) {
            *error = "texture " + std::to_string(index) + ": format " + std::to_string(t.format) + ", row stride " +
                     std::to_string(t.row_stride) + " for width " + std::to_string(t.width) +
                     " is not an RGBA8 or R8 image this copy knows";
        }
        return STDGEN_STATUS_FORMAT_UNSUPPORTED;
    }
    TextureBuffer b;
    b.width = t.width;
    b.height = t.height;
    b.kind = t.kind;
    b.layer = t.layer;
    b.srgb = t.color_space == STDGEN_COLOR_SPACE_SRGB;
    b.texels.resize(static_cast<size_t>(t.width) * t.height * 4);
    const bool swap = order == TexelOrder::BGRA;
    for (uint32_t y = 0; y < t.height; ++y) {
        const uint8_t *src = t.pixels + static_cast<size_t>(t.row_stride) * y;
        uint8_t *dst = b.texels.data() + static_cast<size_t>(t.width) * 4 * y;
        for (uint32_t x = 0; x < t.width; ++x, dst += 4) {
            if (channels == 1) {
                dst[0] = dst[1] = dst[2] = src[x];
                dst[3] = 255;
                continue;
            }
            const uint8_t *px = src + 4 * static_cast<size_t>(x);
            dst[0] = swap ? px[2] : px[0];
            dst[1] = px[1];
            dst[2] = swap ? px[0] : px[2];
            dst[3] = px[3];
        }
    }
    out = std::move(b);
    return STDGEN_STATUS_OK;
}

/// The iris UV offset for a look direction (`stdgen_gaze_offset`): how far the iris picture moves; an
/// engine adds minus it to the iris material's UVs. Returns STDGEN_STATUS_OK, or the failing status with
/// `*error` set (e.g. no gaze contract: textures off, or no eyes found).
inline stdgen_status gaze_offset(const stdgen_result *result, float yaw_deg, float pitch_deg, float out_uv[2],
                                 std::string *error) {
    stdgen_status st = stdgen_gaze_offset(result, yaw_deg, pitch_deg, out_uv);
    if (st != STDGEN_STATUS_OK && error != nullptr) *error = describe_failure("stdgen_gaze_offset", st);
    return st;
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
    /// stdgen owns; returns at once. `texture_size` > 0 asks for the game asset: game triangle budgets, a
    /// UV atlas and `texture_size`-square baked textures per layer, and the face layers.
    stdgen_status submit_reference(const stdgen_context *ctx, uint32_t gx, uint32_t gy, uint32_t gz,
                                   std::string *error, uint32_t texture_size = 0) {
        reset();
        stdgen_generate_desc gd = grid_desc(gx, gy, gz, texture_size);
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
                                uint32_t view_count, uint32_t gx, uint32_t gy, uint32_t gz, std::string *error,
                                uint32_t texture_size = 0) {
        reset();
        stdgen_generate_desc gd = grid_desc(gx, gy, gz, texture_size);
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
    static stdgen_generate_desc grid_desc(uint32_t gx, uint32_t gy, uint32_t gz, uint32_t texture_size) {
        stdgen_generate_desc gd;
        std::memset(&gd, 0, sizeof gd);
        gd.struct_size = sizeof gd;
        gd.grid_x = gx;
        gd.grid_y = gy;
        gd.grid_z = gz;
        if (texture_size > 0) {
            for (uint32_t &t : gd.triangles) t = STDGEN_TRIANGLES_GAME;
            gd.texture_size = texture_size;
        }
        return gd;
    }

    stdgen_job *job_ = nullptr;
};

} // namespace stdgen_engine
