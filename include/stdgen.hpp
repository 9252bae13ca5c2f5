/*
 * stdgen.hpp: a header-only C++17 wrapper of stdgen.h.
 *
 * Handles (context, model, job, result) own their C handle and are move-only; layer data comes as
 * span-like views borrowed from the result. Every fallible call returns stdgen::expected<T> (or
 * stdgen::status): with exceptions (the default), value() throws stdgen::error when it holds a failure;
 * define STDGEN_HPP_NO_EXCEPTIONS (e.g. with -fno-exceptions) and value() on a failure calls
 * STDGEN_HPP_FAIL(status) instead (default std::abort()), so check ok() first.
 *
 *   auto ctx = stdgen::context::create().value();
 *   auto job = stdgen::job::submit_reference(ctx, stdgen::generate_desc()).value();
 *   while (job.poll().state <= STDGEN_JOB_RUNNING) { ... one frame ... }
 *   stdgen::result r = job.take_result().value();
 *   for (const float p : r.layer(0).value().positions()) { ... }
 *
 * Thread rules and statuses are those of the C functions (stdgen.h).
 */
#ifndef STDGEN_HPP
#define STDGEN_HPP

#include "stdgen.h"

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <utility>

#ifndef STDGEN_HPP_NO_EXCEPTIONS
#include <stdexcept>
#endif

#ifndef STDGEN_HPP_FAIL
#define STDGEN_HPP_FAIL(status) std::abort()
#endif

namespace stdgen {

/// A borrowed, read-only run of `size()` elements (std::span's shape, for C++17).
template <class T> class span {
  public:
    constexpr span() noexcept = default;
    constexpr span(T *data, std::size_t size) noexcept : data_(data), size_(size) {}
    constexpr T *data() const noexcept { return data_; }
    constexpr std::size_t size() const noexcept { return size_; }
    constexpr bool empty() const noexcept { return size_ == 0; }
    constexpr T *begin() const noexcept { return data_; }
    constexpr T *end() const noexcept { return data_ + size_; }
    constexpr T &operator[](std::size_t i) const noexcept { return data_[i]; }

  private:
    T *data_ = nullptr;
    std::size_t size_ = 0;
};

/// A call's outcome: the status and, on failure, the calling thread's message at the time.
class status {
  public:
    status() = default;
    /// Captures `code` and, unless it is OK, stdgen_last_error_message().
    explicit status(stdgen_status code) : code_(code) {
        if (code != STDGEN_STATUS_OK) message_ = stdgen_last_error_message();
    }
    bool ok() const noexcept { return code_ == STDGEN_STATUS_OK; }
    explicit operator bool() const noexcept { return ok(); }
    stdgen_status code() const noexcept { return code_; }
    /// "STDGEN_STATUS_..." for the code.
    const char *name() const noexcept { return stdgen_status_string(code_); }
    const std::string &message() const noexcept { return message_; }

  private:
    stdgen_status code_ = STDGEN_STATUS_OK;
    std::string message_;
};

#ifndef STDGEN_HPP_NO_EXCEPTIONS
/// Thrown by value() / check() on a failure: what() is "STDGEN_STATUS_...: message".
class error : public std::runtime_error {
  public:
    explicit error(const status &s) : std::runtime_error(std::string(s.name()) + ": " + s.message()), status_(s) {}
    const stdgen::status &get_status() const noexcept { return status_; }

  private:
    stdgen::status status_;
};
#endif

/// Throws (or STDGEN_HPP_FAIL) if `s` is a failure.
inline void check(const status &s) {
    if (!s.ok()) {
#ifndef STDGEN_HPP_NO_EXCEPTIONS
        throw error(s);
#else
        STDGEN_HPP_FAIL(s);
#endif
    }
}

/// A value or the status of the failure that prevented it.
template <class T> class expected {
  public:
    expected(T value) : value_(std::move(value)) {}
    expected(status failure) : status_(std::move(failure)) {}
    bool ok() const noexcept { return status_.ok(); }
    explicit operator bool() const noexcept { return ok(); }
    const stdgen::status &get_status() const noexcept { return status_; }
    /// The value; on a failure throws stdgen::error (or STDGEN_HPP_FAIL without exceptions).
    T &value() & {
        check(status_);
        return value_;
    }
    T &&value() && {
        check(status_);
        return std::move(value_);
    }

  private:
    T value_{};
    stdgen::status status_;
};

namespace detail {
/// Move-only owner of a C handle with its destroy function.
template <class H, void (*Destroy)(H *)> class handle {
  public:
    handle() noexcept = default;
    explicit handle(H *h) noexcept : h_(h) {}
    handle(const handle &) = delete;
    handle &operator=(const handle &) = delete;
    handle(handle &&o) noexcept : h_(std::exchange(o.h_, nullptr)) {}
    handle &operator=(handle &&o) noexcept {
        if (this != &o) {
            reset();
            h_ = std::exchange(o.h_, nullptr);
        }
        return *this;
    }
    ~handle() { reset(); }
    void reset() noexcept {
        if (h_) Destroy(h_);
        h_ = nullptr;
    }
    H *get() const noexcept { return h_; }
    explicit operator bool() const noexcept { return h_ != nullptr; }

  private:
    H *h_ = nullptr;
};

template <class T> T zeroed() {
    T t;
    std::memset(&t, 0, sizeof t);
    t.struct_size = sizeof t;
    return t;
}
} // namespace detail

/// A zeroed stdgen_generate_desc (defaults) with struct_size set.
inline stdgen_generate_desc generate_desc() { return detail::zeroed<stdgen_generate_desc>(); }
/// A zeroed stdgen_copy_desc (glTF frame, CCW, u32 indices, f32 colours, nothing copied).
inline stdgen_copy_desc copy_desc() { return detail::zeroed<stdgen_copy_desc>(); }
/// A zeroed stdgen_image with struct_size set.
inline stdgen_image image() { return detail::zeroed<stdgen_image>(); }

/// A Vulkan device and what stdgen made on it.
class context : public detail::handle<stdgen_context, stdgen_context_destroy> {
  public:
    using handle::handle;
    /// `device_index` -1: the default device. `flags`: STDGEN_CONTEXT_*.
    static expected<context> create(int32_t device_index = -1, uint32_t flags = 0) {
        stdgen_context_desc d = detail::zeroed<stdgen_context_desc>();
        d.abi_version = STDGEN_ABI_VERSION;
        d.device_index = device_index;
        d.flags = flags;
        stdgen_context *c = nullptr;
        status s(stdgen_context_create(&d, &c));
        if (!s) return s;
        return context(c);
    }
};

/// Loaded S-LRM weights.
class model : public detail::handle<stdgen_model, stdgen_model_destroy> {
  public:
    using handle::handle;
    static expected<model> load(const context &ctx, const char *path, const char *face_path = nullptr) {
        stdgen_model_desc d = detail::zeroed<stdgen_model_desc>();
        d.path = path;
        d.face_path = face_path;
        stdgen_model *m = nullptr;
        status s(stdgen_model_load(ctx.get(), &d, &m));
        if (!s) return s;
        return model(m);
    }
};

/// One layer, borrowed from its result (valid while the result lives).
class layer_view {
  public:
    layer_view() = default;
    explicit layer_view(const stdgen_layer_view &v) : v_(v) {}
    const char *name() const noexcept { return v_.name; }
    uint32_t semantic() const noexcept { return v_.semantic; }
    bool empty() const noexcept { return v_.empty != 0; }
    uint32_t vertex_count() const noexcept { return v_.vertex_count; }
    /// x, y, z per vertex (glTF frame).
    span<const float> positions() const noexcept { return {v_.positions, 3 * std::size_t(v_.vertex_count)}; }
    span<const float> normals() const noexcept { return {v_.normals, 3 * std::size_t(v_.vertex_count)}; }
    /// RGBA per vertex.
    span<const float> colors() const noexcept { return {v_.colors, 4 * std::size_t(v_.vertex_count)}; }
    /// u, v per vertex; empty when the layer has none.
    span<const float> uvs() const noexcept {
        return v_.has_uvs ? span<const float>{v_.uvs, 2 * std::size_t(v_.vertex_count)} : span<const float>{};
    }
    /// 3 per triangle, counter-clockwise front faces.
    span<const uint32_t> indices() const noexcept { return {v_.indices, v_.index_count}; }
    /// Whether the layer has baked textures (and tangents). False from a library older than this header.
    bool has_textures() const noexcept { return grown() && v_.has_textures != 0; }
    /// x, y, z, w (bitangent sign) per vertex; empty without textures.
    span<const float> tangents() const noexcept {
        return grown() && v_.tangents ? span<const float>{v_.tangents, 4 * std::size_t(v_.vertex_count)}
                                      : span<const float>{};
    }
    /// Per vertex, the welded vertex it was split from at a UV seam; empty without a UV atlas.
    span<const uint32_t> weld() const noexcept {
        return grown() && v_.weld ? span<const uint32_t>{v_.weld, v_.vertex_count} : span<const uint32_t>{};
    }
    /// Index for result::texture, or STDGEN_NO_TEXTURE.
    uint32_t base_color_texture() const noexcept { return grown() ? v_.base_color_texture : STDGEN_NO_TEXTURE; }
    /// Index for result::texture, or STDGEN_NO_TEXTURE.
    uint32_t normal_texture() const noexcept { return grown() ? v_.normal_texture : STDGEN_NO_TEXTURE; }
    const stdgen_layer_view &raw() const noexcept { return v_; }

  private:
    /// Whether the library filled the fields appended after the first ABI 2 layout.
    bool grown() const noexcept { return v_.struct_size >= offsetof(stdgen_layer_view, reserved); }
    stdgen_layer_view v_{};
};

/// One texture, borrowed from its result (valid while the result lives).
class texture_view {
  public:
    texture_view() = default;
    explicit texture_view(const stdgen_texture_view &v) : v_(v) {}
    uint32_t width() const noexcept { return v_.width; }
    uint32_t height() const noexcept { return v_.height; }
    /// Bytes from one row to the next.
    uint32_t row_stride() const noexcept { return v_.row_stride; }
    /// STDGEN_TEXTURE_FORMAT_*.
    uint32_t format() const noexcept { return v_.format; }
    /// STDGEN_COLOR_SPACE_*.
    uint32_t color_space() const noexcept { return v_.color_space; }
    /// STDGEN_TEXTURE_* (later versions add kinds).
    uint32_t kind() const noexcept { return v_.kind; }
    /// The layer it belongs to.
    uint32_t layer() const noexcept { return v_.layer; }
    /// height() * row_stride() bytes, rows top to bottom.
    span<const uint8_t> pixels() const noexcept {
        return {v_.pixels, std::size_t(v_.height) * std::size_t(v_.row_stride)};
    }
    const stdgen_texture_view &raw() const noexcept { return v_; }

  private:
    stdgen_texture_view v_{};
};

/// A generated character.
class result : public detail::handle<stdgen_result, stdgen_result_destroy> {
  public:
    using handle::handle;
    uint32_t layer_count() const {
        uint32_t n = 0;
        check(status(stdgen_result_layer_count(get(), &n)));
        return n;
    }
    expected<layer_view> layer(uint32_t index) const {
        stdgen_layer_view v = detail::zeroed<stdgen_layer_view>();
        status s(stdgen_result_layer(get(), index, &v));
        if (!s) return s;
        return layer_view(v);
    }
    /// The byte sizes `desc`'s buffers need for layer `index`.
    expected<stdgen_copy_sizes> copy_bounds(uint32_t index, const stdgen_copy_desc &desc) const {
        stdgen_copy_sizes sizes = detail::zeroed<stdgen_copy_sizes>();
        status s(stdgen_result_layer_copy_bounds(get(), index, &desc, &sizes));
        if (!s) return s;
        return sizes;
    }
    /// Writes layer `index` into `desc`'s buffers (nothing on failure).
    status copy(uint32_t index, const stdgen_copy_desc &desc) const {
        return status(stdgen_result_layer_copy(get(), index, &desc));
    }
    status save_glb(const char *path) const { return status(stdgen_result_save_glb(get(), path)); }
    /// Textures in the result (2 per textured layer).
    uint32_t texture_count() const {
        uint32_t n = 0;
        check(status(stdgen_result_texture_count(get(), &n)));
        return n;
    }
    /// Texture `index` (a layer_view's base_color_texture() / normal_texture()).
    expected<texture_view> texture(uint32_t index) const {
        stdgen_texture_view v = detail::zeroed<stdgen_texture_view>();
        status s(stdgen_result_texture(get(), index, &v));
        if (!s) return s;
        return texture_view(v);
    }
};

/// A generation on a thread of stdgen's. Destroying it cancels and joins it.
class job : public detail::handle<stdgen_job, stdgen_job_destroy> {
  public:
    using handle::handle;
    static expected<job> submit_reference(const context &ctx, const stdgen_generate_desc &desc) {
        stdgen_job *j = nullptr;
        status s(stdgen_job_submit_reference(ctx.get(), &desc, &j));
        if (!s) return s;
        return job(j);
    }
    static expected<job> submit_images(const context &ctx, const model &m, span<const stdgen_image> views,
                                       const stdgen_generate_desc &desc) {
        stdgen_job *j = nullptr;
        status s(stdgen_job_submit_images(ctx.get(), m.get(), views.data(), uint32_t(views.size()), &desc, &j));
        if (!s) return s;
        return job(j);
    }
    /// State, stage and fraction; never blocks.
    stdgen_job_progress poll() const {
        stdgen_job_progress p = detail::zeroed<stdgen_job_progress>();
        check(status(stdgen_job_poll(get(), &p)));
        return p;
    }
    /// True when the job finished within `timeout_ms` (STDGEN_WAIT_FOREVER: no limit).
    bool wait(uint32_t timeout_ms = STDGEN_WAIT_FOREVER) const {
        stdgen_status s = stdgen_job_wait(get(), timeout_ms);
        if (s == STDGEN_STATUS_TIMEOUT) return false;
        check(status(s));
        return true;
    }
    void cancel() const { check(status(stdgen_job_cancel(get()))); }
    /// The result of a done job (once), or the job's failure.
    expected<result> take_result() const {
        stdgen_result *r = nullptr;
        status s(stdgen_job_take_result(get(), &r));
        if (!s) return s;
        return result(r);
    }
};

} // namespace stdgen

#endif
