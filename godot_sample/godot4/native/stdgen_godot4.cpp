// stdgen's Godot 4 GDExtension: a `StdgenCharacter` node (extends Node3D) that generates stdgen's reference
// character on a stdgen job without blocking the game loop and shows it as one MeshInstance3D per layer
// (ArrayMesh; by default with UVs, tangents and the baked base colour and normal map as ImageTextures on a
// StandardMaterial3D, else vertex colours as albedo).
//
// Written in C++17 against the plain C gdextension_interface.h (Godot 4.3's, as the gdextension-api crate
// ships it; no godot-cpp). Layer data comes through StdgenMeshBuilder.h (the engine-independent part shared
// with the Unreal plugin, tested against libstdgen by tools/engines/mesh_builder_test.cpp): Godot's frame is
// glTF's (+Y up, metres, the character faces +Z) and Godot's front faces are clockwise, so layers are copied
// with STDGEN_FRAME_GODOT + STDGEN_WINDING_CW.
//
// GDScript API:
//   generate_reference(grid: int) -> bool   starts a job at grid x grid x (grid * 3 / 2); false (and
//                                           get_last_error()) if it was refused; bakes texture_size-square
//                                           textures (set_texture_size(n), default 1024; 0: vertex colours)
//   set_texture_size(n: int)                16..4096, or 0 for vertex colours (checked by the library)
//   gaze_offset(yaw_deg: float, pitch_deg: float) -> Vector2   the last result's stdgen_gaze_offset (the
//                                           iris UV offset; (0, 0) and get_last_error() when there is none)
//   is_generating() -> bool, get_progress() -> float (0..1), get_layer_count() -> int (meshes built),
//   get_last_error() -> String, cancel()
//   signals: generated(layers: int), generation_failed(message: String)
// The job is polled once per frame from _process; when it is done the meshes are built on the main thread.
// Not here: generation from six images (the C ABI has it; needs a model path property), the face's iris and
// brow/lash overlay surfaces (the C ABI's copy-out takes layers only; stdgen_result_face_primitive has them).
#include "StdgenMeshBuilder.h"
#include "gdextension_interface.h"
#include "godot_api.h"

#include <cstdint>
#include <cstring>
#include <new>
#include <string>
#include <vector>

namespace {

// ---- the interface functions the extension uses -------------------------------------------------------

struct Api {
    GDExtensionInterfaceGetProcAddress get_proc = nullptr;
    GDExtensionClassLibraryPtr library = nullptr;
    GDExtensionInterfaceClassdbConstructObject construct_object = nullptr;
    GDExtensionInterfaceClassdbGetMethodBind get_method_bind = nullptr;
    GDExtensionInterfaceClassdbRegisterExtensionClass3 register_class = nullptr;
    GDExtensionInterfaceClassdbRegisterExtensionClassMethod register_method = nullptr;
    GDExtensionInterfaceClassdbRegisterExtensionClassSignal register_signal = nullptr;
    GDExtensionInterfaceClassdbUnregisterExtensionClass unregister_class = nullptr;
    GDExtensionInterfaceObjectSetInstance object_set_instance = nullptr;
    GDExtensionInterfaceObjectSetInstanceBinding object_set_instance_binding = nullptr;
    GDExtensionInterfaceObjectMethodBindPtrcall ptrcall = nullptr;
    GDExtensionInterfaceObjectMethodBindCall bind_call = nullptr;
    GDExtensionInterfaceStringNameNewWithLatin1Chars string_name_new = nullptr;
    GDExtensionInterfaceStringNewWithUtf8Chars string_new = nullptr;
    GDExtensionInterfaceVariantGetType variant_get_type = nullptr;
    GDExtensionInterfaceVariantNewCopy variant_new_copy = nullptr;
    GDExtensionInterfaceVariantDestroy variant_destroy = nullptr;
    GDExtensionInterfaceGetVariantFromTypeConstructor from_type = nullptr;
    GDExtensionInterfaceGetVariantToTypeConstructor to_type = nullptr;
    GDExtensionInterfaceVariantGetPtrConstructor ptr_constructor = nullptr;
    GDExtensionInterfaceVariantGetPtrDestructor ptr_destructor = nullptr;
    GDExtensionInterfaceVariantGetPtrBuiltinMethod builtin_method = nullptr;
    GDExtensionInterfaceVariantGetPtrOperatorEvaluator operator_evaluator = nullptr;
    GDExtensionInterfaceArrayOperatorIndex array_index = nullptr;
    GDExtensionInterfacePackedVector3ArrayOperatorIndex vec3_index = nullptr;
    GDExtensionInterfacePackedColorArrayOperatorIndex color_index = nullptr;
    GDExtensionInterfacePackedInt32ArrayOperatorIndex int32_index = nullptr;
    GDExtensionInterfacePackedVector2ArrayOperatorIndex vec2_index = nullptr;
    GDExtensionInterfacePackedFloat32ArrayOperatorIndex float32_index = nullptr;
    GDExtensionInterfacePackedByteArrayOperatorIndex byte_index = nullptr;
    GDExtensionInterfaceObjectDestroy object_destroy = nullptr;
    GDExtensionInterfacePrintError print_error = nullptr;
    GDExtensionInterfaceObjectGetInstanceId object_id = nullptr;
    GDExtensionInterfaceObjectGetInstanceFromId object_from_id = nullptr;
};
Api g;

template <typename F> bool load(F &out, const char *name) {
    out = reinterpret_cast<F>(g.get_proc(name));
    return out != nullptr;
}

void report_error(const std::string &message) {
    if (g.print_error != nullptr) g.print_error(message.c_str(), "StdgenCharacter", __FILE__, __LINE__, 1);
}

// ---- builtin values as opaque storage ----------------------------------------------------------------------

// The interface's pointer types are distinct opaque struct pointers in C++; P(x) converts to whichever the
// call takes.
struct Ptr {
    void *p;
    template <typename T> operator T *() const { return static_cast<T *>(p); }
};
Ptr P(const void *p) { return Ptr{const_cast<void *>(p)}; }

// A builtin value of `Size` bytes, constructed by its type's default constructor, destroyed by its destructor.
template <GDExtensionVariantType Type, size_t Size> struct Builtin {
    alignas(8) unsigned char data[Size];
    Builtin() { g.ptr_constructor(Type, 0)(P(data), nullptr); }
    ~Builtin() { g.ptr_destructor(Type)(P(data)); }
    Builtin(const Builtin &) = delete;
    Builtin &operator=(const Builtin &) = delete;
    Ptr ptr() { return P(data); }
    Ptr ptr() const { return P(data); }
};

struct StringName {
    alignas(8) unsigned char data[STDGEN_GD_SIZE_StringName];
    explicit StringName(const char *s) { g.string_name_new(P(data), s, 0); }
    ~StringName() { g.ptr_destructor(GDEXTENSION_VARIANT_TYPE_STRING_NAME)(P(data)); }
    StringName(const StringName &) = delete;
    StringName &operator=(const StringName &) = delete;
    Ptr ptr() { return P(data); }
    Ptr ptr() const { return P(data); }
};

struct String {
    alignas(8) unsigned char data[STDGEN_GD_SIZE_String];
    explicit String(const char *s) { g.string_new(P(data), s); }
    ~String() { g.ptr_destructor(GDEXTENSION_VARIANT_TYPE_STRING)(P(data)); }
    String(const String &) = delete;
    String &operator=(const String &) = delete;
    Ptr ptr() { return P(data); }
};

struct Variant {
    alignas(8) unsigned char data[STDGEN_GD_SIZE_Variant];
    Variant() { std::memset(data, 0, sizeof data); } // Nil
    ~Variant() { g.variant_destroy(P(data)); }
    Variant(const Variant &) = delete;
    Variant &operator=(const Variant &) = delete;
    Ptr ptr() { return P(data); }
};

// Builds `v` from a value of `type` (a copy: packed arrays share their buffer copy-on-write).
void variant_from(Variant &v, GDExtensionVariantType type, void *value) {
    g.variant_destroy(v.ptr());
    g.from_type(type)(v.ptr(), P(value));
}

using Array = Builtin<GDEXTENSION_VARIANT_TYPE_ARRAY, STDGEN_GD_SIZE_Array>;
using Dictionary = Builtin<GDEXTENSION_VARIANT_TYPE_DICTIONARY, STDGEN_GD_SIZE_Dictionary>;
using PackedVector3Array = Builtin<GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR3_ARRAY, STDGEN_GD_SIZE_PackedVector3Array>;
using PackedColorArray = Builtin<GDEXTENSION_VARIANT_TYPE_PACKED_COLOR_ARRAY, STDGEN_GD_SIZE_PackedColorArray>;
using PackedInt32Array = Builtin<GDEXTENSION_VARIANT_TYPE_PACKED_INT32_ARRAY, STDGEN_GD_SIZE_PackedInt32Array>;
using PackedVector2Array = Builtin<GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR2_ARRAY, STDGEN_GD_SIZE_PackedVector2Array>;
using PackedFloat32Array = Builtin<GDEXTENSION_VARIANT_TYPE_PACKED_FLOAT32_ARRAY, STDGEN_GD_SIZE_PackedFloat32Array>;
using PackedByteArray = Builtin<GDEXTENSION_VARIANT_TYPE_PACKED_BYTE_ARRAY, STDGEN_GD_SIZE_PackedByteArray>;

// `resize(n)` of a builtin array type (returns an Error code as int).
bool resize(GDExtensionVariantType type, Ptr self, const char *type_name, int64_t hash, int64_t n) {
    StringName name("resize");
    GDExtensionPtrBuiltInMethod m = g.builtin_method(type, name.ptr(), hash);
    if (m == nullptr) {
        report_error(std::string("no ") + type_name + ".resize with hash " + std::to_string(hash));
        return false;
    }
    const GDExtensionConstTypePtr args[1] = {P(&n)};
    int64_t err = 0;
    m(self, args, P(&err), 1);
    return err == 0;
}

// ---- method binds ---------------------------------------------------------------------------------------

struct Binds {
    GDExtensionMethodBindPtr add_surface = nullptr, set_mesh = nullptr, set_material_override = nullptr,
                             set_flag = nullptr, add_child = nullptr, set_name = nullptr, set_process = nullptr,
                             queue_free = nullptr, emit_signal = nullptr, image_from_data = nullptr,
                             texture_from_image = nullptr, set_texture = nullptr, set_feature = nullptr,
                             unreference = nullptr;
};
Binds b;

bool bind(GDExtensionMethodBindPtr &out, const char *cls, const char *method, int64_t hash) {
    StringName c(cls), m(method);
    out = g.get_method_bind(c.ptr(), m.ptr(), hash);
    if (out == nullptr) report_error(std::string("no method ") + cls + "." + method + " with hash " + std::to_string(hash));
    return out != nullptr;
}

GDExtensionObjectPtr construct(const char *cls) {
    StringName c(cls);
    return g.construct_object(c.ptr());
}

// ---- the node ---------------------------------------------------------------------------------------------

stdgen_context *g_ctx = nullptr; // created on first use, destroyed at deinitialisation

struct StdgenCharacter {
    GDExtensionObjectPtr self = nullptr;
    stdgen_engine::Job job;
    stdgen_engine::JobState state;
    std::vector<GDObjectInstanceID> meshes; // the MeshInstance3D children this node added
    std::string last_error;
    int64_t layer_count = 0;
    int64_t texture_size = 1024;
    stdgen_result *result = nullptr; // the last result, for gaze_offset
    StdgenCharacter() = default;
    StdgenCharacter(const StdgenCharacter &) = delete;
    StdgenCharacter &operator=(const StdgenCharacter &) = delete;
    ~StdgenCharacter() {
        job.reset(); // cancels and joins a running job first
        stdgen_result_destroy(result);
    }
};

// Drops one reference the extension holds on a RefCounted object (destroying it if it was the last).
void unref(GDExtensionObjectPtr obj) {
    if (obj == nullptr) return;
    GDExtensionBool died = 0;
    g.ptrcall(b.unreference, obj, nullptr, P(&died));
    if (died) g.object_destroy(obj);
}

// An ImageTexture of `t` (RGBA8 rows), or nullptr. Static methods returning Ref<T> write a Ref into the
// return slot: the extension then holds one reference on the object (dropped with unref()).
GDExtensionObjectPtr make_texture(const stdgen_engine::TextureBuffer &t) {
    PackedByteArray bytes;
    const int64_t n = static_cast<int64_t>(t.texels.size());
    if (n == 0 || !resize(GDEXTENSION_VARIANT_TYPE_PACKED_BYTE_ARRAY, bytes.ptr(), "PackedByteArray",
                          STDGEN_GD_HASH_PackedByteArray_resize, n))
        return nullptr;
    std::memcpy(g.byte_index(bytes.ptr(), 0), t.texels.data(), t.texels.size());
    int64_t w = t.width, h = t.height, format = STDGEN_GD_Image_FORMAT_RGBA8;
    GDExtensionBool mipmaps = 0;
    GDExtensionObjectPtr image = nullptr;
    {
        const GDExtensionConstTypePtr args[5] = {P(&w), P(&h), P(&mipmaps), P(&format), bytes.ptr()};
        g.ptrcall(b.image_from_data, nullptr, args, P(&image));
    }
    if (image == nullptr) {
        report_error("Image.create_from_data(" + std::to_string(w) + ", " + std::to_string(h) + ") failed");
        return nullptr;
    }
    GDExtensionObjectPtr texture = nullptr;
    {
        const GDExtensionConstTypePtr args[1] = {P(&image)};
        g.ptrcall(b.texture_from_image, nullptr, args, P(&texture));
    }
    unref(image); // the texture keeps what it needs of the image
    if (texture == nullptr) report_error("ImageTexture.create_from_image failed");
    return texture;
}

// BaseMaterial3D.set_texture(param, texture), then the extension's reference on the texture is dropped (the
// material keeps its own).
void set_material_texture(GDExtensionObjectPtr material, int64_t param, GDExtensionObjectPtr texture) {
    if (texture == nullptr) return;
    const GDExtensionConstTypePtr args[2] = {P(&param), P(&texture)};
    g.ptrcall(b.set_texture, material, args, nullptr);
    unref(texture);
}

void set_process(StdgenCharacter *c, bool on) {
    GDExtensionBool v = on ? 1 : 0;
    const GDExtensionConstTypePtr args[1] = {P(&v)};
    g.ptrcall(b.set_process, c->self, args, nullptr);
}

void emit(StdgenCharacter *c, const char *signal, Variant &arg) {
    Variant name;
    StringName sn(signal);
    variant_from(name, GDEXTENSION_VARIANT_TYPE_STRING_NAME, sn.ptr());
    const GDExtensionConstVariantPtr args[2] = {name.ptr(), arg.ptr()};
    Variant ret;
    GDExtensionCallError err{};
    g.bind_call(b.emit_signal, c->self, args, 2, ret.ptr(), &err);
    if (err.error != GDEXTENSION_CALL_OK) report_error(std::string("emit_signal(") + signal + ") failed");
}

void fail(StdgenCharacter *c, const std::string &message) {
    c->last_error = message;
    report_error(message);
    String s(message.c_str());
    Variant v;
    variant_from(v, GDEXTENSION_VARIANT_TYPE_STRING, s.ptr());
    emit(c, "generation_failed", v);
}

void free_meshes(StdgenCharacter *c) {
    // By instance id: a child the game freed meanwhile is skipped, not touched.
    for (GDObjectInstanceID id : c->meshes) {
        GDExtensionObjectPtr m = g.object_from_id(id);
        if (m != nullptr) g.ptrcall(b.queue_free, m, nullptr, nullptr);
    }
    c->meshes.clear();
    c->layer_count = 0;
}

// One MeshInstance3D child for one layer: ArrayMesh (vertices, normals, colours, indices; UVs and tangents
// when baked) + a material with the baked base colour and normal map (`base_color` / `normal`, empty when
// none), or albedo from the vertex colours.
bool add_layer(StdgenCharacter *c, const stdgen_engine::MeshBuffers &m, const stdgen_engine::TextureBuffer &base_color,
               const stdgen_engine::TextureBuffer &normal) {
    const int64_t nv = static_cast<int64_t>(m.vertex_count());
    const int64_t ni = static_cast<int64_t>(m.indices.size());
    PackedVector3Array verts, normals;
    PackedColorArray colors;
    PackedInt32Array indices;
    if (!resize(GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR3_ARRAY, verts.ptr(), "PackedVector3Array",
                STDGEN_GD_HASH_PackedVector3Array_resize, nv) ||
        !resize(GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR3_ARRAY, normals.ptr(), "PackedVector3Array",
                STDGEN_GD_HASH_PackedVector3Array_resize, nv) ||
        !resize(GDEXTENSION_VARIANT_TYPE_PACKED_COLOR_ARRAY, colors.ptr(), "PackedColorArray",
                STDGEN_GD_HASH_PackedColorArray_resize, nv) ||
        !resize(GDEXTENSION_VARIANT_TYPE_PACKED_INT32_ARRAY, indices.ptr(), "PackedInt32Array",
                STDGEN_GD_HASH_PackedInt32Array_resize, ni))
        return false;
    // Vector3 is 3 floats and Color 4 floats in a single-precision (float_64) build: one copy per array.
    static_assert(sizeof(float) == 4, "float");
    if (nv == 0 || ni == 0) return false; // callers skip empty layers
    std::memcpy(g.vec3_index(verts.ptr(), 0), m.positions.data(), m.positions.size() * sizeof(float));
    std::memcpy(g.vec3_index(normals.ptr(), 0), m.normals.data(), m.normals.size() * sizeof(float));
    std::memcpy(g.color_index(colors.ptr(), 0), m.colors.data(), m.colors.size() * sizeof(float));
    std::memcpy(g.int32_index(indices.ptr(), 0), m.indices.data(), m.indices.size() * sizeof(int32_t));

    Array arrays;
    if (!resize(GDEXTENSION_VARIANT_TYPE_ARRAY, arrays.ptr(), "Array", STDGEN_GD_HASH_Array_resize,
                STDGEN_GD_Mesh_ARRAY_MAX))
        return false;
    auto put = [&](int64_t slot, GDExtensionVariantType type, void *value) {
        Variant v;
        variant_from(v, type, value);
        GDExtensionVariantPtr dst = g.array_index(arrays.ptr(), slot);
        g.variant_destroy(dst);
        g.variant_new_copy(P(dst), v.ptr());
    };
    put(STDGEN_GD_Mesh_ARRAY_VERTEX, GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR3_ARRAY, verts.ptr());
    put(STDGEN_GD_Mesh_ARRAY_NORMAL, GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR3_ARRAY, normals.ptr());
    put(STDGEN_GD_Mesh_ARRAY_COLOR, GDEXTENSION_VARIANT_TYPE_PACKED_COLOR_ARRAY, colors.ptr());
    put(STDGEN_GD_Mesh_ARRAY_INDEX, GDEXTENSION_VARIANT_TYPE_PACKED_INT32_ARRAY, indices.ptr());
    // UV (0, 0) is the first texel row in Godot as in glTF; tangents are glTF's (Godot's frame is glTF's).
    PackedVector2Array uvs;
    PackedFloat32Array tangents;
    const bool baked = m.uvs.size() == static_cast<size_t>(nv) * 2 && m.tangents.size() == static_cast<size_t>(nv) * 4 &&
                       !base_color.texels.empty();
    if (baked) {
        if (!resize(GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR2_ARRAY, uvs.ptr(), "PackedVector2Array",
                    STDGEN_GD_HASH_PackedVector2Array_resize, nv) ||
            !resize(GDEXTENSION_VARIANT_TYPE_PACKED_FLOAT32_ARRAY, tangents.ptr(), "PackedFloat32Array",
                    STDGEN_GD_HASH_PackedFloat32Array_resize, nv * 4))
            return false;
        static_assert(STDGEN_GD_SIZE_Vector2 == 2 * sizeof(float), "Vector2 is 2 floats in a float_64 build");
        std::memcpy(g.vec2_index(uvs.ptr(), 0), m.uvs.data(), m.uvs.size() * sizeof(float));
        std::memcpy(g.float32_index(tangents.ptr(), 0), m.tangents.data(), m.tangents.size() * sizeof(float));
        put(STDGEN_GD_Mesh_ARRAY_TEX_UV, GDEXTENSION_VARIANT_TYPE_PACKED_VECTOR2_ARRAY, uvs.ptr());
        put(STDGEN_GD_Mesh_ARRAY_TANGENT, GDEXTENSION_VARIANT_TYPE_PACKED_FLOAT32_ARRAY, tangents.ptr());
    }

    // Refcounted objects from construct_object start unowned: the first Ref (set_mesh's, set_material's)
    // takes them over, so the MeshInstance3D ends up their only owner.
    GDExtensionObjectPtr mesh = construct("ArrayMesh");
    GDExtensionObjectPtr material = construct("StandardMaterial3D");
    GDExtensionObjectPtr instance = construct("MeshInstance3D");
    if (mesh == nullptr || material == nullptr || instance == nullptr) {
        report_error("could not construct ArrayMesh / StandardMaterial3D / MeshInstance3D");
        return false;
    }
    {
        int64_t primitive = STDGEN_GD_Mesh_PRIMITIVE_TRIANGLES, flags = 0;
        Array blend_shapes;
        Dictionary lods;
        const GDExtensionConstTypePtr args[5] = {P(&primitive), arrays.ptr(), blend_shapes.ptr(), lods.ptr(), P(&flags)};
        g.ptrcall(b.add_surface, mesh, args, nullptr);
    }
    if (baked) {
        // Godot 4 samples albedo textures as sRGB and normal maps as linear data (OpenGL convention, +Y up,
        // as glTF's): stdgen's textures are exactly that.
        set_material_texture(material, STDGEN_GD_BaseMaterial3D_TEXTURE_ALBEDO, make_texture(base_color));
        if (!normal.texels.empty()) {
            int64_t feature = STDGEN_GD_BaseMaterial3D_FEATURE_NORMAL_MAPPING;
            GDExtensionBool on = 1;
            const GDExtensionConstTypePtr args[2] = {P(&feature), P(&on)};
            g.ptrcall(b.set_feature, material, args, nullptr);
            set_material_texture(material, STDGEN_GD_BaseMaterial3D_TEXTURE_NORMAL, make_texture(normal));
        }
    } else {
        int64_t flag = STDGEN_GD_BaseMaterial3D_FLAG_ALBEDO_FROM_VERTEX_COLOR;
        GDExtensionBool on = 1;
        const GDExtensionConstTypePtr args[2] = {P(&flag), P(&on)};
        g.ptrcall(b.set_flag, material, args, nullptr);
    }
    {
        const GDExtensionConstTypePtr args[1] = {P(&mesh)};
        g.ptrcall(b.set_mesh, instance, args, nullptr);
        const GDExtensionConstTypePtr margs[1] = {P(&material)};
        g.ptrcall(b.set_material_override, instance, margs, nullptr);
    }
    {
#if STDGEN_GD_SET_NAME_TAKES_STRING_NAME
        StringName name(m.name.c_str());
#else
        String name(m.name.c_str());
#endif
        const GDExtensionConstTypePtr args[1] = {name.ptr()};
        g.ptrcall(b.set_name, instance, args, nullptr);
    }
    {
        GDExtensionBool readable = 0;
        int64_t internal = STDGEN_GD_Node_INTERNAL_MODE_DISABLED;
        const GDExtensionConstTypePtr args[3] = {P(&instance), P(&readable), P(&internal)};
        g.ptrcall(b.add_child, c->self, args, nullptr);
    }
    c->meshes.push_back(g.object_id(instance));
    return true;
}

void finish(StdgenCharacter *c) {
    set_process(c, false);
    stdgen_result *result = nullptr;
    std::string err;
    if (c->job.take_result(&result, &err) != STDGEN_STATUS_OK) {
        fail(c, err);
        return;
    }
    std::vector<stdgen_engine::MeshBuffers> layers;
    stdgen_status st = stdgen_engine::copy_all_layers(result, stdgen_engine::Target::Godot, layers, &err);
    // Each layer's base colour and normal map, RGBA8 as Godot's Image::FORMAT_RGBA8 takes them.
    std::vector<stdgen_engine::TextureBuffer> base_colors(layers.size()), normals(layers.size());
    for (size_t i = 0; i < layers.size() && st == STDGEN_STATUS_OK; ++i) {
        const stdgen_engine::TexelOrder order = stdgen_engine::texel_order_of(stdgen_engine::Target::Godot);
        if (layers[i].base_color_texture != UINT32_MAX)
            st = stdgen_engine::copy_texture(result, layers[i].base_color_texture, order, base_colors[i], &err);
        if (st == STDGEN_STATUS_OK && layers[i].normal_texture != UINT32_MAX)
            st = stdgen_engine::copy_texture(result, layers[i].normal_texture, order, normals[i], &err);
    }
    if (st != STDGEN_STATUS_OK) {
        stdgen_result_destroy(result);
        fail(c, err);
        return;
    }
    stdgen_result_destroy(c->result);
    c->result = result; // kept for gaze_offset
    free_meshes(c);
    for (size_t i = 0; i < layers.size(); ++i) {
        const auto &layer = layers[i];
        if (layer.vertex_count() == 0 || layer.indices.empty()) continue; // a layer the field had nothing of
        if (!add_layer(c, layer, base_colors[i], normals[i])) {
            fail(c, "could not build the mesh of layer '" + layer.name + "'");
            return;
        }
        ++c->layer_count;
    }
    Variant v;
    int64_t n = c->layer_count;
    variant_from(v, GDEXTENSION_VARIANT_TYPE_INT, &n);
    emit(c, "generated", v);
}

void process(StdgenCharacter *c) {
    if (!c->job.active()) return;
    std::string err;
    if (c->job.poll(c->state, &err) != STDGEN_STATUS_OK) {
        c->job.reset();
        set_process(c, false);
        fail(c, err);
        return;
    }
    if (c->state.finished()) finish(c);
}

bool generate_reference(StdgenCharacter *c, int64_t grid) {
    if (c->job.active()) {
        // Replacing it would cancel and join it here, blocking the game loop until its next progress point.
        c->last_error = "generate_reference: a generation is already running; cancel() it and wait for generation_failed";
        report_error(c->last_error);
        return false;
    }
    if (c->texture_size < 0 || c->texture_size > 4096) {
        c->last_error = "generate_reference: texture size " + std::to_string(c->texture_size) +
                        " is out of range (0 for vertex colours, or 16..4096)";
        report_error(c->last_error);
        return false;
    }
    if (grid < 2 || grid > 1024) {
        c->last_error = "generate_reference: grid " + std::to_string(grid) + " is out of range (2..1024)";
        report_error(c->last_error);
        return false;
    }
    if (g_ctx == nullptr) {
        stdgen_context_desc cd;
        std::memset(&cd, 0, sizeof cd);
        cd.struct_size = sizeof cd;
        cd.abi_version = STDGEN_ABI_VERSION;
        cd.device_index = -1;
        const stdgen_status st = stdgen_context_create(&cd, &g_ctx);
        if (st != STDGEN_STATUS_OK) {
            g_ctx = nullptr;
            c->last_error = stdgen_engine::describe_failure("stdgen_context_create", st);
            report_error(c->last_error);
            return false;
        }
    }
    const uint32_t xy = static_cast<uint32_t>(grid), z = static_cast<uint32_t>(grid * 3 / 2);
    std::string err;
    if (c->job.submit_reference(g_ctx, xy, xy, z, &err, static_cast<uint32_t>(c->texture_size)) != STDGEN_STATUS_OK) {
        c->last_error = err;
        report_error(err);
        return false;
    }
    c->state = stdgen_engine::JobState{};
    c->last_error.clear();
    set_process(c, true);
    return true;
}

// ---- class registration ---------------------------------------------------------------------------------

StringName *g_class_name = nullptr;
StringName *g_process_name = nullptr;

void *binding_create(void *, void *) { return nullptr; }
void binding_free(void *, void *, void *) {}
GDExtensionBool binding_reference(void *, void *, GDExtensionBool) { return 1; }
const GDExtensionInstanceBindingCallbacks k_binding = {binding_create, binding_free, binding_reference};

GDExtensionObjectPtr create_instance(void *) {
    GDExtensionObjectPtr obj = construct("Node3D");
    StdgenCharacter *c = new (std::nothrow) StdgenCharacter();
    if (obj == nullptr || c == nullptr) return obj;
    c->self = obj;
    g.object_set_instance(obj, g_class_name->ptr(), P(c));
    g.object_set_instance_binding(obj, g.library, c, &k_binding);
    return obj;
}

void free_instance(void *, GDExtensionClassInstancePtr instance) {
    // Cancels and joins a running job; the MeshInstance3D children belong to the tree.
    delete reinterpret_cast<StdgenCharacter *>(instance);
}

void call_process(GDExtensionClassInstancePtr instance, const GDExtensionConstTypePtr *, GDExtensionTypePtr) {
    process(reinterpret_cast<StdgenCharacter *>(instance));
}

bool string_name_equal(GDExtensionConstStringNamePtr a, const StringName &b_name) {
    GDExtensionBool eq = 0;
    g.operator_evaluator(GDEXTENSION_VARIANT_OP_EQUAL, GDEXTENSION_VARIANT_TYPE_STRING_NAME,
                         GDEXTENSION_VARIANT_TYPE_STRING_NAME)(P(a), b_name.ptr(), P(&eq));
    return eq != 0;
}

GDExtensionClassCallVirtual get_virtual(void *, GDExtensionConstStringNamePtr name) {
    return string_name_equal(name, *g_process_name) ? call_process : nullptr;
}

// The exposed methods, each as a Variant call and a ptrcall.
enum class Method { GenerateReference, IsGenerating, GetProgress, GetLayerCount, GetLastError, Cancel, SetTextureSize, GazeOffset };

// A method's arguments, already converted: at most two, ints or floats.
struct Args {
    int64_t i = 0;
    double f[2] = {0.0, 0.0};
};

// The iris UV offset of the last result for a look direction; (0, 0) with the error set when there is none.
void gaze_offset(StdgenCharacter *c, double yaw, double pitch, float out[2]) {
    out[0] = out[1] = 0.0f;
    if (c->result == nullptr) {
        c->last_error = "gaze_offset: no character generated yet";
        report_error(c->last_error);
        return;
    }
    std::string err;
    if (stdgen_engine::gaze_offset(c->result, static_cast<float>(yaw), static_cast<float>(pitch), out, &err) !=
        STDGEN_STATUS_OK) {
        c->last_error = err;
        report_error(err);
        out[0] = out[1] = 0.0f;
    }
}

void write_return(Method m, StdgenCharacter *c, const Args &a, bool ptr, void *ret) {
    const int64_t arg = a.i;
    switch (m) {
    case Method::SetTextureSize:
        c->texture_size = arg;
        break;
    case Method::GazeOffset: {
        float v[2];
        gaze_offset(c, a.f[0], a.f[1], v);
        if (ptr)
            std::memcpy(ret, v, sizeof v); // Vector2 is 2 floats (float_64 build)
        else
            g.from_type(GDEXTENSION_VARIANT_TYPE_VECTOR2)(P(ret), P(v));
        break;
    }
    case Method::GenerateReference:
    case Method::IsGenerating: {
        const bool v = m == Method::GenerateReference ? generate_reference(c, arg) : c->job.active();
        GDExtensionBool bv = v ? 1 : 0;
        if (ptr)
            *static_cast<GDExtensionBool *>(ret) = bv;
        else
            g.from_type(GDEXTENSION_VARIANT_TYPE_BOOL)(P(ret), P(&bv));
        break;
    }
    case Method::GetProgress: {
        double v = c->job.active() ? c->state.overall : (c->layer_count > 0 ? 1.0 : 0.0);
        if (ptr)
            *static_cast<double *>(ret) = v;
        else
            g.from_type(GDEXTENSION_VARIANT_TYPE_FLOAT)(P(ret), P(&v));
        break;
    }
    case Method::GetLayerCount: {
        int64_t v = c->layer_count;
        if (ptr)
            *static_cast<int64_t *>(ret) = v;
        else
            g.from_type(GDEXTENSION_VARIANT_TYPE_INT)(P(ret), P(&v));
        break;
    }
    case Method::GetLastError: {
        if (ptr) {
            g.ptr_destructor(GDEXTENSION_VARIANT_TYPE_STRING)(P(ret));
            g.string_new(P(ret), c->last_error.c_str());
        } else {
            String s(c->last_error.c_str());
            g.from_type(GDEXTENSION_VARIANT_TYPE_STRING)(P(ret), s.ptr());
        }
        break;
    }
    case Method::Cancel:
        c->job.cancel();
        break;
    }
}

// Number of arguments of `m` and whether they are floats (else one int).
int arg_count(Method m) {
    return m == Method::GenerateReference || m == Method::SetTextureSize ? 1 : m == Method::GazeOffset ? 2 : 0;
}
bool takes_floats(Method m) { return m == Method::GazeOffset; }

void method_call(void *userdata, GDExtensionClassInstancePtr instance, const GDExtensionConstVariantPtr *args,
                 GDExtensionInt argc, GDExtensionVariantPtr ret, GDExtensionCallError *error) {
    const Method m = static_cast<Method>(reinterpret_cast<uintptr_t>(userdata));
    const GDExtensionInt want = arg_count(m);
    if (argc != want) {
        error->error = argc < want ? GDEXTENSION_CALL_ERROR_TOO_FEW_ARGUMENTS : GDEXTENSION_CALL_ERROR_TOO_MANY_ARGUMENTS;
        error->expected = static_cast<int32_t>(want);
        return;
    }
    Args a;
    for (GDExtensionInt i = 0; i < want; ++i) {
        const GDExtensionVariantType t = g.variant_get_type(args[i]);
        // A float parameter takes an int too (GDScript's 20 for 20.0).
        const bool ok = takes_floats(m) ? (t == GDEXTENSION_VARIANT_TYPE_FLOAT || t == GDEXTENSION_VARIANT_TYPE_INT)
                                        : t == GDEXTENSION_VARIANT_TYPE_INT;
        if (!ok) {
            error->error = GDEXTENSION_CALL_ERROR_INVALID_ARGUMENT;
            error->argument = static_cast<int32_t>(i);
            error->expected = takes_floats(m) ? GDEXTENSION_VARIANT_TYPE_FLOAT : GDEXTENSION_VARIANT_TYPE_INT;
            return;
        }
        if (!takes_floats(m)) {
            g.to_type(GDEXTENSION_VARIANT_TYPE_INT)(P(&a.i), P(args[i]));
        } else if (t == GDEXTENSION_VARIANT_TYPE_INT) {
            int64_t v = 0;
            g.to_type(GDEXTENSION_VARIANT_TYPE_INT)(P(&v), P(args[i]));
            a.f[i] = static_cast<double>(v);
        } else {
            g.to_type(GDEXTENSION_VARIANT_TYPE_FLOAT)(P(&a.f[i]), P(args[i]));
        }
    }
    error->error = GDEXTENSION_CALL_OK;
    write_return(m, reinterpret_cast<StdgenCharacter *>(instance), a, false, ret);
}

void method_ptrcall(void *userdata, GDExtensionClassInstancePtr instance, const GDExtensionConstTypePtr *args,
                    GDExtensionTypePtr ret) {
    const Method m = static_cast<Method>(reinterpret_cast<uintptr_t>(userdata));
    Args a;
    // ptrcall passes ints as int64 and floats as double.
    if (takes_floats(m)) {
        for (int i = 0; i < arg_count(m); ++i) a.f[i] = *static_cast<const double *>(static_cast<const void *>(args[i]));
    } else if (arg_count(m) == 1) {
        a.i = *static_cast<const int64_t *>(static_cast<const void *>(args[0]));
    }
    write_return(m, reinterpret_cast<StdgenCharacter *>(instance), a, true, ret);
}

void register_method(const char *name, Method m, GDExtensionVariantType ret_type, const char *arg_name,
                     const char *arg2_name = nullptr) {
    StringName method_name(name);
    StringName empty("");
    StringName arg_sn(arg_name != nullptr ? arg_name : ""), arg2_sn(arg2_name != nullptr ? arg2_name : "");
    String hint("");
    GDExtensionPropertyInfo ret_info = {ret_type, empty.ptr(), empty.ptr(), 0, hint.ptr(), 6 /* default usage */};
    const GDExtensionVariantType arg_type = takes_floats(m) ? GDEXTENSION_VARIANT_TYPE_FLOAT : GDEXTENSION_VARIANT_TYPE_INT;
    GDExtensionPropertyInfo arg_info[2] = {{arg_type, arg_sn.ptr(), empty.ptr(), 0, hint.ptr(), 6},
                                           {arg_type, arg2_sn.ptr(), empty.ptr(), 0, hint.ptr(), 6}};
    GDExtensionClassMethodArgumentMetadata ret_meta = GDEXTENSION_METHOD_ARGUMENT_METADATA_NONE;
    const GDExtensionClassMethodArgumentMetadata one_meta = takes_floats(m)
                                                                ? GDEXTENSION_METHOD_ARGUMENT_METADATA_REAL_IS_DOUBLE
                                                                : GDEXTENSION_METHOD_ARGUMENT_METADATA_INT_IS_INT32;
    GDExtensionClassMethodArgumentMetadata arg_meta[2] = {one_meta, one_meta};
    GDExtensionClassMethodInfo info{};
    info.name = method_name.ptr();
    info.method_userdata = reinterpret_cast<void *>(static_cast<uintptr_t>(m));
    info.call_func = method_call;
    info.ptrcall_func = method_ptrcall;
    info.method_flags = GDEXTENSION_METHOD_FLAGS_DEFAULT;
    info.has_return_value = ret_type != GDEXTENSION_VARIANT_TYPE_NIL ? 1 : 0;
    info.return_value_info = &ret_info;
    info.return_value_metadata = ret_meta;
    info.argument_count = static_cast<uint32_t>(arg_count(m));
    info.arguments_info = arg_info;
    info.arguments_metadata = arg_meta;
    g.register_method(g.library, g_class_name->ptr(), &info);
}

void register_signal(const char *name, GDExtensionVariantType type, const char *arg_name) {
    StringName signal(name), arg(arg_name), empty("");
    String hint("");
    GDExtensionPropertyInfo info = {type, arg.ptr(), empty.ptr(), 0, hint.ptr(), 6};
    g.register_signal(g.library, g_class_name->ptr(), signal.ptr(), &info, 1);
}

void initialize(void *, GDExtensionInitializationLevel level) {
    if (level != GDEXTENSION_INITIALIZATION_SCENE) return;
    g_class_name = new StringName("StdgenCharacter");
    g_process_name = new StringName("_process");
    if (!bind(b.add_surface, "ArrayMesh", "add_surface_from_arrays", STDGEN_GD_HASH_ArrayMesh_add_surface_from_arrays) ||
        !bind(b.set_mesh, "MeshInstance3D", "set_mesh", STDGEN_GD_HASH_MeshInstance3D_set_mesh) ||
        !bind(b.set_material_override, "GeometryInstance3D", "set_material_override",
              STDGEN_GD_HASH_GeometryInstance3D_set_material_override) ||
        !bind(b.set_flag, "BaseMaterial3D", "set_flag", STDGEN_GD_HASH_BaseMaterial3D_set_flag) ||
        !bind(b.add_child, "Node", "add_child", STDGEN_GD_HASH_Node_add_child) ||
        !bind(b.set_name, "Node", "set_name", STDGEN_GD_HASH_Node_set_name) ||
        !bind(b.set_process, "Node", "set_process", STDGEN_GD_HASH_Node_set_process) ||
        !bind(b.queue_free, "Node", "queue_free", STDGEN_GD_HASH_Node_queue_free) ||
        !bind(b.emit_signal, "Object", "emit_signal", STDGEN_GD_HASH_Object_emit_signal) ||
        !bind(b.image_from_data, "Image", "create_from_data", STDGEN_GD_HASH_Image_create_from_data) ||
        !bind(b.texture_from_image, "ImageTexture", "create_from_image", STDGEN_GD_HASH_ImageTexture_create_from_image) ||
        !bind(b.set_texture, "BaseMaterial3D", "set_texture", STDGEN_GD_HASH_BaseMaterial3D_set_texture) ||
        !bind(b.set_feature, "BaseMaterial3D", "set_feature", STDGEN_GD_HASH_BaseMaterial3D_set_feature) ||
        !bind(b.unreference, "RefCounted", "unreference", STDGEN_GD_HASH_RefCounted_unreference))
        return; // each failure was reported by name; the class is not registered
    StringName parent("Node3D");
    GDExtensionClassCreationInfo3 info{};
    info.is_exposed = 1;
    info.create_instance_func = create_instance;
    info.free_instance_func = free_instance;
    info.get_virtual_func = get_virtual;
    g.register_class(g.library, g_class_name->ptr(), parent.ptr(), &info);
    register_method("generate_reference", Method::GenerateReference, GDEXTENSION_VARIANT_TYPE_BOOL, "grid");
    register_method("is_generating", Method::IsGenerating, GDEXTENSION_VARIANT_TYPE_BOOL, nullptr);
    register_method("get_progress", Method::GetProgress, GDEXTENSION_VARIANT_TYPE_FLOAT, nullptr);
    register_method("get_layer_count", Method::GetLayerCount, GDEXTENSION_VARIANT_TYPE_INT, nullptr);
    register_method("get_last_error", Method::GetLastError, GDEXTENSION_VARIANT_TYPE_STRING, nullptr);
    register_method("cancel", Method::Cancel, GDEXTENSION_VARIANT_TYPE_NIL, nullptr);
    register_method("set_texture_size", Method::SetTextureSize, GDEXTENSION_VARIANT_TYPE_NIL, "size");
    register_method("gaze_offset", Method::GazeOffset, GDEXTENSION_VARIANT_TYPE_VECTOR2, "yaw_deg", "pitch_deg");
    register_signal("generated", GDEXTENSION_VARIANT_TYPE_INT, "layers");
    register_signal("generation_failed", GDEXTENSION_VARIANT_TYPE_STRING, "message");
}

void deinitialize(void *, GDExtensionInitializationLevel level) {
    if (level != GDEXTENSION_INITIALIZATION_SCENE || g_class_name == nullptr) return;
    g.unregister_class(g.library, g_class_name->ptr());
    stdgen_context_destroy(g_ctx);
    g_ctx = nullptr;
    delete g_process_name;
    delete g_class_name;
    g_process_name = g_class_name = nullptr;
}

} // namespace

extern "C" __attribute__((visibility("default"))) GDExtensionBool
stdgen_godot4_init(GDExtensionInterfaceGetProcAddress get_proc_address, GDExtensionClassLibraryPtr library,
                   GDExtensionInitialization *init) {
    g.get_proc = get_proc_address;
    g.library = library;
    const bool ok = load(g.construct_object, "classdb_construct_object") &&
                    load(g.get_method_bind, "classdb_get_method_bind") &&
                    load(g.register_class, "classdb_register_extension_class3") &&
                    load(g.register_method, "classdb_register_extension_class_method") &&
                    load(g.register_signal, "classdb_register_extension_class_signal") &&
                    load(g.unregister_class, "classdb_unregister_extension_class") &&
                    load(g.object_set_instance, "object_set_instance") &&
                    load(g.object_set_instance_binding, "object_set_instance_binding") &&
                    load(g.ptrcall, "object_method_bind_ptrcall") && load(g.bind_call, "object_method_bind_call") &&
                    load(g.string_name_new, "string_name_new_with_latin1_chars") &&
                    load(g.string_new, "string_new_with_utf8_chars") &&
                    load(g.variant_get_type, "variant_get_type") && load(g.variant_new_copy, "variant_new_copy") &&
                    load(g.variant_destroy, "variant_destroy") &&
                    load(g.from_type, "get_variant_from_type_constructor") &&
                    load(g.to_type, "get_variant_to_type_constructor") &&
                    load(g.ptr_constructor, "variant_get_ptr_constructor") &&
                    load(g.ptr_destructor, "variant_get_ptr_destructor") &&
                    load(g.builtin_method, "variant_get_ptr_builtin_method") &&
                    load(g.operator_evaluator, "variant_get_ptr_operator_evaluator") &&
                    load(g.array_index, "array_operator_index") &&
                    load(g.vec3_index, "packed_vector3_array_operator_index") &&
                    load(g.color_index, "packed_color_array_operator_index") &&
                    load(g.int32_index, "packed_int32_array_operator_index") &&
                    load(g.vec2_index, "packed_vector2_array_operator_index") &&
                    load(g.float32_index, "packed_float32_array_operator_index") &&
                    load(g.byte_index, "packed_byte_array_operator_index") &&
                    load(g.object_destroy, "object_destroy") && load(g.print_error, "print_error") &&
                    load(g.object_id, "object_get_instance_id") &&
                    load(g.object_from_id, "object_get_instance_from_id");
    if (!ok) return 0;
    init->minimum_initialization_level = GDEXTENSION_INITIALIZATION_SCENE;
    init->userdata = nullptr;
    init->initialize = initialize;
    init->deinitialize = deinitialize;
    return 1;
}
