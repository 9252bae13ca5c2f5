/* stdgen for Godot 3: a GDNative (NativeScript 1.0) class `StdgenCharacter`, base Spatial.
 *
 * Built with gcc against Godot 3's gdnative headers (core API 1.0 only, which every Godot 3.x has) and
 * linked against libstdgen.so (rpath $ORIGIN: the library sits next to this plugin in res://bin/).
 *
 * GDScript methods:
 *   generate(grid_x, grid_y, grid_z[, texture_size]) -> bool
 *                                              Generates the built-in reference character. Blocks for the
 *                                               whole generation; safe to call from a Thread (it touches no
 *                                               node). texture_size 0 (the default): full meshes with vertex
 *                                               colours; 16..4096: game triangle budgets, a UV atlas and
 *                                               baked textures per layer, and the face layers. On false,
 *                                               get_error() says why and the previous result, if any, is kept.
 *   build_meshes() -> int                      Main thread: one ArrayMesh + MeshInstance child per layer,
 *                                               named after the layer. Vertex colours as albedo, or, when
 *                                               baked, UVs, tangents and a SpatialMaterial with the base
 *                                               colour (sRGB) and normal map as ImageTextures; the body then
 *                                               gets two more surfaces: the iris (surface 1, alpha scissor,
 *                                               clamped: move it with uv1_offset) and the brow/lash overlay
 *                                               (surface 2, alpha blend). Returns the number of
 *                                               MeshInstances added, -1 on failure.
 *   face_info() -> Dictionary                  stdgen_result_gaze: available, reason, eye_count,
 *                                               suggested_yaw_deg, suggested_pitch_deg.
 *   gaze_offset(yaw_deg, pitch_deg) -> Vector2 stdgen_gaze_offset: how far the iris picture moves in UV;
 *                                               set the iris material's uv1_offset to -offset (null and
 *                                               get_error() when there is no gaze contract).
 *   layer_count() -> int                       Layers of the last result (0 before generate).
 *   layer_info(i) -> Dictionary                What the C ABI says about layer i: name, semantic,
 *                                               vertex_count, index_count, empty, first_triangle (glTF CCW).
 *   save_glb(path) -> bool                     stdgen_result_save_glb.
 *   get_error() -> String                      The last failure, with the offending value.
 *
 * Winding: stdgen (like glTF) gives counter-clockwise front faces; Godot 3 treats CLOCKWISE triangles as
 * front faces, so build_meshes() swaps the second and third index of every triangle. Frames agree (both
 * +Y up, metres; the character faces +Z), so positions and normals are copied as they are.
 */
#include <gdnative_api_struct.gen.h>
#include <stdgen.h>

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The entry points Godot looks up; everything else stays hidden (-fvisibility=hidden), and GDN_EXPORT is
 * empty outside Windows. */
#define STDGEN_GODOT_EXPORT GDN_EXPORT __attribute__((visibility("default")))

static const godot_gdnative_core_api_struct *api = NULL;
static const godot_gdnative_ext_nativescript_api_struct *nsapi = NULL;

typedef struct {
    godot_object *owner;
    stdgen_context *ctx;
    stdgen_result *result;
    char error[2048];
} character;

static void set_error(character *c, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(c->error, sizeof c->error, fmt, ap);
    va_end(ap);
}

/* "<function>: <status name> (<code>): <library message>" for a failed stdgen call. */
static void set_stdgen_error(character *c, const char *what, stdgen_status s) {
    const char *msg = stdgen_last_error_message();
    set_error(c, "%s: %s (%u): %s", what, stdgen_status_string(s), (unsigned)s, msg ? msg : "(no message)");
}

static void print_line(const char *text) {
    godot_string s = api->godot_string_chars_to_utf8(text);
    api->godot_print(&s);
    api->godot_string_destroy(&s);
}

/* ---- variants ---- */

static godot_variant v_nil(void) {
    godot_variant v;
    api->godot_variant_new_nil(&v);
    return v;
}

static godot_variant v_int(int64_t i) {
    godot_variant v;
    api->godot_variant_new_int(&v, i);
    return v;
}

static godot_variant v_bool(int b) {
    godot_variant v;
    api->godot_variant_new_bool(&v, b ? 1 : 0);
    return v;
}

static godot_variant v_str(const char *text) {
    godot_string s = api->godot_string_chars_to_utf8(text);
    godot_variant v;
    api->godot_variant_new_string(&v, &s);
    api->godot_string_destroy(&s);
    return v;
}

static void dict_set(godot_dictionary *d, const char *key, godot_variant value) {
    godot_variant k = v_str(key);
    api->godot_dictionary_set(d, &k, &value);
    api->godot_variant_destroy(&k);
    api->godot_variant_destroy(&value);
}

/* Calls `cls.method` on `obj` with `argc` variants (which it destroys). The result goes to *out when out is
 * not NULL (caller destroys it), else it is destroyed. Returns 0 and sets the error on a failed call. */
static int call(character *c, const char *cls, const char *method, godot_object *obj, godot_variant *out,
                int argc, godot_variant *args) {
    const godot_variant *argv[8];
    int ok = 1;
    godot_method_bind *bind = api->godot_method_bind_get_method(cls, method);
    if (bind == NULL) {
        set_error(c, "Godot has no method %s.%s", cls, method);
        ok = 0;
    } else {
        for (int i = 0; i < argc; i++) argv[i] = &args[i];
        godot_variant_call_error err;
        godot_variant r = api->godot_method_bind_call(bind, obj, argv, argc, &err);
        if (err.error != GODOT_CALL_ERROR_CALL_OK) {
            set_error(c, "%s.%s failed: call error %d (argument %d)", cls, method, (int)err.error, err.argument);
            ok = 0;
        }
        if (out && ok) {
            *out = r;
        } else {
            api->godot_variant_destroy(&r);
        }
    }
    for (int i = 0; i < argc; i++) api->godot_variant_destroy(&args[i]);
    return ok;
}

/* Object.set(property, value). */
static int set_property(character *c, godot_object *obj, const char *property, godot_variant value) {
    godot_variant args[2] = {v_str(property), value};
    return call(c, "Object", "set", obj, NULL, 2, args);
}

static godot_object *new_object(character *c, const char *cls) {
    godot_class_constructor ctor = api->godot_get_class_constructor(cls);
    godot_object *o = ctor ? ctor() : NULL;
    if (o == NULL) set_error(c, "Godot cannot construct a %s", cls);
    return o;
}

/* An integer argument of a GDScript call, refusing anything else with a message naming it. */
static int int_arg(character *c, const char *method, int num_args, godot_variant **args, int index,
                   const char *name, int64_t *out) {
    if (index >= num_args) {
        set_error(c, "%s: argument %d (%s) is missing", method, index + 1, name);
        return 0;
    }
    godot_variant_type t = api->godot_variant_get_type(args[index]);
    if (t != GODOT_VARIANT_TYPE_INT) {
        set_error(c, "%s: %s must be an int, got variant type %d", method, name, (int)t);
        return 0;
    }
    *out = api->godot_variant_as_int(args[index]);
    return 1;
}

/* A number (int or float) argument of a GDScript call. */
static int real_arg(character *c, const char *method, int num_args, godot_variant **args, int index,
                    const char *name, double *out) {
    if (index >= num_args) {
        set_error(c, "%s: argument %d (%s) is missing", method, index + 1, name);
        return 0;
    }
    godot_variant_type t = api->godot_variant_get_type(args[index]);
    if (t != GODOT_VARIANT_TYPE_INT && t != GODOT_VARIANT_TYPE_REAL) {
        set_error(c, "%s: %s must be a number, got variant type %d", method, name, (int)t);
        return 0;
    }
    *out = api->godot_variant_as_real(args[index]);
    return 1;
}

/* ---- instance lifetime ---- */

static GDCALLINGCONV void *character_create(godot_object *owner, void *method_data) {
    (void)method_data;
    character *c = api->godot_alloc(sizeof(character));
    memset(c, 0, sizeof *c);
    c->owner = owner;
    return c;
}

static GDCALLINGCONV void character_destroy(godot_object *owner, void *method_data, void *user_data) {
    (void)owner;
    (void)method_data;
    character *c = user_data;
    stdgen_result_destroy(c->result);
    stdgen_context_destroy(c->ctx);
    api->godot_free(c);
}

/* ---- methods ---- */

static GDCALLINGCONV godot_variant m_generate(godot_object *obj, void *md, void *ud, int num_args,
                                             godot_variant **args) {
    (void)obj;
    (void)md;
    character *c = ud;
    const char *names[3] = {"grid_x", "grid_y", "grid_z"};
    int64_t grid[3];
    int64_t texture_size = 0;
    if (num_args != 3 && num_args != 4) {
        set_error(c, "generate: takes 3 or 4 arguments (grid_x, grid_y, grid_z[, texture_size]), got %d", num_args);
        return v_bool(0);
    }
    /* The library checks the range (16..4096) and names the value; only the type is checked here. */
    if (num_args == 4 && !int_arg(c, "generate", num_args, args, 3, "texture_size", &texture_size)) return v_bool(0);
    if (texture_size < 0 || texture_size > 0xffffffffLL) {
        set_error(c, "generate: texture_size = %lld is out of range (0, or 16 to 4096 texels)", (long long)texture_size);
        return v_bool(0);
    }
    for (int i = 0; i < 3; i++) {
        if (!int_arg(c, "generate", num_args, args, i, names[i], &grid[i])) return v_bool(0);
        if (grid[i] <= 0 || grid[i] > 4096) {
            set_error(c, "generate: %s = %lld is out of range (1 to 4096 grid cubes)", names[i], (long long)grid[i]);
            return v_bool(0);
        }
    }
    if (c->ctx == NULL) {
        stdgen_context_desc cd;
        memset(&cd, 0, sizeof cd);
        cd.struct_size = sizeof cd;
        cd.abi_version = STDGEN_ABI_VERSION;
        cd.device_index = -1;
        stdgen_status s = stdgen_context_create(&cd, &c->ctx);
        if (s != STDGEN_STATUS_OK) {
            c->ctx = NULL;
            set_stdgen_error(c, "stdgen_context_create", s);
            return v_bool(0);
        }
    }
    stdgen_generate_desc gd;
    memset(&gd, 0, sizeof gd);
    gd.struct_size = sizeof gd;
    gd.grid_x = (uint32_t)grid[0];
    gd.grid_y = (uint32_t)grid[1];
    gd.grid_z = (uint32_t)grid[2];
    if (texture_size > 0) {
        /* Textures need a UV atlas, and an atlas a triangle budget: the game budgets for every layer. */
        for (int i = 0; i < 5; i++) gd.triangles[i] = STDGEN_TRIANGLES_GAME;
        gd.texture_size = (uint32_t)texture_size;
    }
    stdgen_result *r = NULL;
    stdgen_status s = stdgen_generate_reference(c->ctx, &gd, &r);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_generate_reference", s);
        return v_bool(0);
    }
    /* The previous result (and layer_info on it) stays until a new one exists. */
    stdgen_result_destroy(c->result);
    c->result = r;
    c->error[0] = 0;
    return v_bool(1);
}

static GDCALLINGCONV godot_variant m_get_error(godot_object *obj, void *md, void *ud, int n, godot_variant **a) {
    (void)obj;
    (void)md;
    (void)n;
    (void)a;
    return v_str(((character *)ud)->error);
}

static uint32_t layer_count(const character *c) {
    uint32_t n = 0;
    if (c->result && stdgen_result_layer_count(c->result, &n) != STDGEN_STATUS_OK) n = 0;
    return n;
}

static GDCALLINGCONV godot_variant m_layer_count(godot_object *obj, void *md, void *ud, int n, godot_variant **a) {
    (void)obj;
    (void)md;
    (void)n;
    (void)a;
    return v_int(layer_count(ud));
}

/* The view of layer `index`, or 0 with the error set. */
static int layer_view(character *c, const char *method, int64_t index, stdgen_layer_view *v) {
    if (c->result == NULL) {
        set_error(c, "%s: no result yet (call generate first)", method);
        return 0;
    }
    uint32_t n = layer_count(c);
    if (index < 0 || index >= (int64_t)n) {
        set_error(c, "%s: layer index %lld is out of range (the result has %u layers)", method, (long long)index, n);
        return 0;
    }
    memset(v, 0, sizeof *v);
    v->struct_size = sizeof *v;
    stdgen_status s = stdgen_result_layer(c->result, (uint32_t)index, v);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_result_layer", s);
        return 0;
    }
    return 1;
}

static GDCALLINGCONV godot_variant m_layer_info(godot_object *obj, void *md, void *ud, int num_args,
                                               godot_variant **args) {
    (void)obj;
    (void)md;
    character *c = ud;
    int64_t index;
    stdgen_layer_view v;
    if (!int_arg(c, "layer_info", num_args, args, 0, "index", &index) || !layer_view(c, "layer_info", index, &v)) {
        return v_nil();
    }
    godot_dictionary d;
    api->godot_dictionary_new(&d);
    dict_set(&d, "name", v_str(v.name));
    dict_set(&d, "semantic", v_int(v.semantic));
    dict_set(&d, "vertex_count", v_int(v.vertex_count));
    dict_set(&d, "index_count", v_int(v.index_count));
    dict_set(&d, "empty", v_bool(v.empty != 0));
    godot_array tri;
    api->godot_array_new(&tri);
    for (uint32_t i = 0; i < 3 && v.index_count >= 3; i++) {
        godot_variant e = v_int(v.indices[i]);
        api->godot_array_append(&tri, &e);
        api->godot_variant_destroy(&e);
    }
    godot_variant tv;
    api->godot_variant_new_array(&tv, &tri);
    api->godot_array_destroy(&tri);
    dict_set(&d, "first_triangle", tv);
    godot_variant out;
    api->godot_variant_new_dictionary(&out, &d);
    api->godot_dictionary_destroy(&d);
    return out;
}

/* Godot's Mesh.ArrayType slots and PrimitiveType. */
enum { ARRAY_VERTEX = 0, ARRAY_NORMAL = 1, ARRAY_TANGENT = 2, ARRAY_COLOR = 3, ARRAY_TEX_UV = 4, ARRAY_INDEX = 8, ARRAY_MAX = 9 };
enum { PRIMITIVE_TRIANGLES = 4 };

/* The surface arrays of one layer, in Godot's clockwise winding. */
static godot_array surface_arrays(const stdgen_layer_view *v) {
    godot_pool_vector3_array pos, nrm;
    godot_pool_color_array col;
    godot_pool_int_array idx;
    api->godot_pool_vector3_array_new(&pos);
    api->godot_pool_vector3_array_new(&nrm);
    api->godot_pool_color_array_new(&col);
    api->godot_pool_int_array_new(&idx);
    api->godot_pool_vector3_array_resize(&pos, (godot_int)v->vertex_count);
    api->godot_pool_vector3_array_resize(&nrm, (godot_int)v->vertex_count);
    api->godot_pool_color_array_resize(&col, (godot_int)v->vertex_count);
    api->godot_pool_int_array_resize(&idx, (godot_int)v->index_count);

    godot_pool_vector3_array_write_access *wp = api->godot_pool_vector3_array_write(&pos);
    godot_pool_vector3_array_write_access *wn = api->godot_pool_vector3_array_write(&nrm);
    godot_pool_color_array_write_access *wc = api->godot_pool_color_array_write(&col);
    godot_pool_int_array_write_access *wi = api->godot_pool_int_array_write(&idx);
    godot_vector3 *p = api->godot_pool_vector3_array_write_access_ptr(wp);
    godot_vector3 *n = api->godot_pool_vector3_array_write_access_ptr(wn);
    godot_color *k = api->godot_pool_color_array_write_access_ptr(wc);
    godot_int *ix = api->godot_pool_int_array_write_access_ptr(wi);
    for (uint32_t i = 0; i < v->vertex_count; i++) {
        const float *q = v->positions + 3 * (size_t)i;
        const float *m = v->normals + 3 * (size_t)i;
        const float *r = v->colors + 4 * (size_t)i;
        api->godot_vector3_new(&p[i], q[0], q[1], q[2]);
        api->godot_vector3_new(&n[i], m[0], m[1], m[2]);
        api->godot_color_new_rgba(&k[i], r[0], r[1], r[2], r[3]);
    }
    /* glTF's counter-clockwise (a, b, c) is Godot 3's clockwise (a, c, b). tools/clients/run.sh builds the
     * plugin once with STDGEN_GODOT3_SELF_TEST_KEEP_GLTF_WINDING to show the demo's winding test fails
     * without this conversion; no other build defines it. */
#ifdef STDGEN_GODOT3_SELF_TEST_KEEP_GLTF_WINDING
    const uint32_t second = 1, third = 2;
#else
    const uint32_t second = 2, third = 1;
#endif
    for (uint32_t t = 0; t + 2 < v->index_count; t += 3) {
        ix[t] = (godot_int)v->indices[t];
        ix[t + 1] = (godot_int)v->indices[t + second];
        ix[t + 2] = (godot_int)v->indices[t + third];
    }
    api->godot_pool_vector3_array_write_access_destroy(wp);
    api->godot_pool_vector3_array_write_access_destroy(wn);
    api->godot_pool_color_array_write_access_destroy(wc);
    api->godot_pool_int_array_write_access_destroy(wi);

    godot_array arrays;
    api->godot_array_new(&arrays);
    api->godot_array_resize(&arrays, ARRAY_MAX);
    godot_variant e;
    api->godot_variant_new_pool_vector3_array(&e, &pos);
    api->godot_array_set(&arrays, ARRAY_VERTEX, &e);
    api->godot_variant_destroy(&e);
    api->godot_variant_new_pool_vector3_array(&e, &nrm);
    api->godot_array_set(&arrays, ARRAY_NORMAL, &e);
    api->godot_variant_destroy(&e);
    api->godot_variant_new_pool_color_array(&e, &col);
    api->godot_array_set(&arrays, ARRAY_COLOR, &e);
    api->godot_variant_destroy(&e);
    api->godot_variant_new_pool_int_array(&e, &idx);
    api->godot_array_set(&arrays, ARRAY_INDEX, &e);
    api->godot_variant_destroy(&e);
    /* UVs (glTF's and Godot's (0, 0) are both the image's top-left) and tangents (xyz + bitangent sign,
     * which the winding swap does not change: it depends on the UV frame only). */
    if (v->has_uvs && v->uvs) {
        godot_pool_vector2_array uv;
        api->godot_pool_vector2_array_new(&uv);
        api->godot_pool_vector2_array_resize(&uv, (godot_int)v->vertex_count);
        godot_pool_vector2_array_write_access *wu = api->godot_pool_vector2_array_write(&uv);
        godot_vector2 *u = api->godot_pool_vector2_array_write_access_ptr(wu);
        for (uint32_t i = 0; i < v->vertex_count; i++) api->godot_vector2_new(&u[i], v->uvs[2 * (size_t)i], v->uvs[2 * (size_t)i + 1]);
        api->godot_pool_vector2_array_write_access_destroy(wu);
        api->godot_variant_new_pool_vector2_array(&e, &uv);
        api->godot_array_set(&arrays, ARRAY_TEX_UV, &e);
        api->godot_variant_destroy(&e);
        api->godot_pool_vector2_array_destroy(&uv);
    }
    if (v->has_textures && v->tangents) {
        godot_pool_real_array tg;
        api->godot_pool_real_array_new(&tg);
        api->godot_pool_real_array_resize(&tg, (godot_int)(4 * (size_t)v->vertex_count));
        godot_pool_real_array_write_access *wt = api->godot_pool_real_array_write(&tg);
        godot_real *t = api->godot_pool_real_array_write_access_ptr(wt);
        for (size_t i = 0; i < 4 * (size_t)v->vertex_count; i++) t[i] = v->tangents[i];
        api->godot_pool_real_array_write_access_destroy(wt);
        api->godot_variant_new_pool_real_array(&e, &tg);
        api->godot_array_set(&arrays, ARRAY_TANGENT, &e);
        api->godot_variant_destroy(&e);
        api->godot_pool_real_array_destroy(&tg);
    }
    api->godot_pool_vector3_array_destroy(&pos);
    api->godot_pool_vector3_array_destroy(&nrm);
    api->godot_pool_color_array_destroy(&col);
    api->godot_pool_int_array_destroy(&idx);
    return arrays;
}

/* Godot 3's Image.FORMAT_RGBA8 and Texture.FLAG_* bits. */
enum { IMAGE_FORMAT_RGBA8 = 5 };
enum { TEX_MIPMAPS = 1, TEX_REPEAT = 2, TEX_FILTER = 4, TEX_CONVERT_TO_LINEAR = 16 };

/* An ImageTexture (in *out, holding its reference) of result texture `index`, with Texture flags `flags`.
 * Returns 0 with the error set. */
static int texture_variant(character *c, uint32_t index, int flags, godot_variant *out) {
    stdgen_texture_view t;
    memset(&t, 0, sizeof t);
    t.struct_size = sizeof t;
    stdgen_status s = stdgen_result_texture(c->result, index, &t);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_result_texture", s);
        return 0;
    }
    if (t.format != STDGEN_TEXTURE_FORMAT_RGBA8 || t.row_stride < 4 * t.width) {
        set_error(c, "texture %u: format %u, row stride %u for width %u: this plugin takes tightly sized RGBA8 rows",
                  index, t.format, t.row_stride, t.width);
        return 0;
    }
    /* Image.create_from_data takes tightly packed rows, top row first (as stdgen gives them). */
    godot_pool_byte_array bytes;
    api->godot_pool_byte_array_new(&bytes);
    api->godot_pool_byte_array_resize(&bytes, (godot_int)(4 * (size_t)t.width * t.height));
    godot_pool_byte_array_write_access *wb = api->godot_pool_byte_array_write(&bytes);
    uint8_t *dst = api->godot_pool_byte_array_write_access_ptr(wb);
    for (uint32_t y = 0; y < t.height; y++) {
        memcpy(dst + 4 * (size_t)t.width * y, t.pixels + (size_t)t.row_stride * y, 4 * (size_t)t.width);
    }
    api->godot_pool_byte_array_write_access_destroy(wb);

    godot_object *image = new_object(c, "Image");
    if (image == NULL) {
        api->godot_pool_byte_array_destroy(&bytes);
        return 0;
    }
    godot_variant image_v;
    api->godot_variant_new_object(&image_v, image);
    godot_variant create[5] = {v_int(t.width), v_int(t.height), v_bool(0), v_int(IMAGE_FORMAT_RGBA8)};
    api->godot_variant_new_pool_byte_array(&create[4], &bytes);
    api->godot_pool_byte_array_destroy(&bytes);
    int ok = call(c, "Image", "create_from_data", image, NULL, 5, create);
    godot_object *texture = ok ? new_object(c, "ImageTexture") : NULL;
    if (texture) {
        api->godot_variant_new_object(out, texture);
        godot_variant from[2];
        api->godot_variant_new_copy(&from[0], &image_v);
        from[1] = v_int(flags);
        ok = call(c, "ImageTexture", "create_from_image", texture, NULL, 2, from);
        if (!ok) api->godot_variant_destroy(out);
    } else {
        ok = 0;
    }
    api->godot_variant_destroy(&image_v);
    return ok;
}

static godot_variant v_real(double x) {
    godot_variant v;
    api->godot_variant_new_real(&v, x);
    return v;
}

/* What a surface of a layer mesh is: the layer itself, or one of the body's face overlays. */
enum surface_kind { SURFACE_LAYER, SURFACE_IRIS, SURFACE_BROW_LASH };

/* Sets a texture property of `material` to result texture `index`. */
static int set_texture(character *c, godot_object *material, const char *property, uint32_t index, int flags) {
    godot_variant tex;
    if (!texture_variant(c, index, flags, &tex)) return 0;
    return set_property(c, material, property, tex);
}

/* The SpatialMaterial (in *out, holding its reference) of a surface. */
static int make_material(character *c, const stdgen_layer_view *v, enum surface_kind kind, godot_variant *out) {
    godot_object *material = new_object(c, "SpatialMaterial");
    if (material == NULL) return 0;
    api->godot_variant_new_object(out, material);
    int ok;
    if (kind == SURFACE_LAYER && !v->has_textures) {
        /* stdgen's colours are linear, as glTF's COLOR_0 is: no sRGB conversion. */
        ok = set_property(c, material, "vertex_color_use_as_albedo", v_bool(1)) &&
             set_property(c, material, "roughness", v_int(1));
    } else if (kind == SURFACE_LAYER) {
        /* The base colour is sRGB (Godot converts it to linear when sampling); the normal map is linear,
         * tangent space with +Y up as glTF's (and Godot 3's) convention has it. */
        ok = set_texture(c, material, "albedo_texture", v->base_color_texture, TEX_MIPMAPS | TEX_FILTER | TEX_CONVERT_TO_LINEAR) &&
             set_property(c, material, "normal_enabled", v_bool(1)) &&
             set_texture(c, material, "normal_texture", v->normal_texture, TEX_MIPMAPS | TEX_FILTER) &&
             set_property(c, material, "roughness", v_real(0.8));
    } else {
        /* The overlays sample their own textures clamped to the edge (no TEX_REPEAT), so the iris can
         * move by its UV offset without wrapping. Iris: alpha scissor at 0.5; brow/lash: alpha blend. */
        ok = set_texture(c, material, "albedo_texture", v->base_color_texture, TEX_MIPMAPS | TEX_FILTER | TEX_CONVERT_TO_LINEAR) &&
             set_property(c, material, "roughness", v_real(0.6)) &&
             (kind == SURFACE_IRIS
                  ? set_property(c, material, "params_use_alpha_scissor", v_bool(1)) &&
                        set_property(c, material, "params_alpha_scissor_threshold", v_real(0.5))
                  : set_property(c, material, "flags_transparent", v_bool(1)));
    }
    if (!ok) api->godot_variant_destroy(out);
    return ok;
}

/* Adds `v` as surface `surface` of `mesh`, with its material. */
static int add_surface(character *c, godot_object *mesh, const stdgen_layer_view *v, enum surface_kind kind,
                       int64_t surface) {
    godot_array arrays = surface_arrays(v);
    godot_array no_blend_shapes;
    api->godot_array_new(&no_blend_shapes);
    godot_variant add[4];
    add[0] = v_int(PRIMITIVE_TRIANGLES);
    api->godot_variant_new_array(&add[1], &arrays);
    api->godot_variant_new_array(&add[2], &no_blend_shapes);
    add[3] = v_int(0); /* no compression: Godot keeps stdgen's floats as they are */
    api->godot_array_destroy(&arrays);
    api->godot_array_destroy(&no_blend_shapes);
    if (!call(c, "ArrayMesh", "add_surface_from_arrays", mesh, NULL, 4, add)) return 0;
    godot_variant mat_v;
    if (!make_material(c, v, kind, &mat_v)) return 0;
    godot_variant sm[2] = {v_int(surface), mat_v}; /* call() destroys both */
    return call(c, "ArrayMesh", "surface_set_material", mesh, NULL, 2, sm);
}

/* The body's face overlays (iris, then brow/lash) as surfaces 1 and 2 when the result has a gaze contract. */
static int add_face_surfaces(character *c, godot_object *mesh) {
    stdgen_gaze_view g;
    memset(&g, 0, sizeof g);
    g.struct_size = sizeof g;
    stdgen_status s = stdgen_result_gaze(c->result, &g);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_result_gaze", s);
        return 0;
    }
    if (!g.available) {
        char line[600];
        snprintf(line, sizeof line, "stdgen: no face layers: %s", g.reason ? g.reason : "");
        print_line(line);
        return 1;
    }
    const uint32_t which[2] = {STDGEN_FACE_PRIMITIVE_IRIS, STDGEN_FACE_PRIMITIVE_BROW_LASH};
    const enum surface_kind kinds[2] = {SURFACE_IRIS, SURFACE_BROW_LASH};
    for (int i = 0; i < 2; i++) {
        stdgen_layer_view p;
        memset(&p, 0, sizeof p);
        p.struct_size = sizeof p;
        s = stdgen_result_face_primitive(c->result, which[i], &p);
        if (s != STDGEN_STATUS_OK) {
            set_stdgen_error(c, "stdgen_result_face_primitive", s);
            return 0;
        }
        if (!add_surface(c, mesh, &p, kinds[i], 1 + i)) return 0;
    }
    return 1;
}

/* One ArrayMesh + MeshInstance child of the owner for layer `v`. */
static int build_layer(character *c, const stdgen_layer_view *v) {
    godot_object *mesh = new_object(c, "ArrayMesh");
    if (mesh == NULL) return 0;
    godot_variant mesh_v; /* holds the mesh's first reference */
    api->godot_variant_new_object(&mesh_v, mesh);

    int ok = add_surface(c, mesh, v, SURFACE_LAYER, 0);
    if (ok && v->has_textures && strcmp(v->name, "body") == 0) ok = add_face_surfaces(c, mesh);

    godot_object *instance = ok ? new_object(c, "MeshInstance") : NULL;
    if (instance) {
        godot_variant instance_v;
        api->godot_variant_new_object(&instance_v, instance);
        godot_variant name[1] = {v_str(v->name)};
        godot_variant set_mesh[1];
        api->godot_variant_new_copy(&set_mesh[0], &mesh_v);
        ok = call(c, "Node", "set_name", instance, NULL, 1, name);
        if (ok) {
            ok = call(c, "MeshInstance", "set_mesh", instance, NULL, 1, set_mesh);
        } else {
            api->godot_variant_destroy(&set_mesh[0]);
        }
        godot_variant child[1] = {instance_v};
        if (ok) {
            ok = call(c, "Node", "add_child", c->owner, NULL, 1, child);
            if (!ok) api->godot_object_destroy(instance);
        } else {
            api->godot_variant_destroy(&instance_v);
            api->godot_object_destroy(instance);
        }
    } else {
        ok = 0;
    }
    api->godot_variant_destroy(&mesh_v);
    if (!ok) {
        char why[2048];
        snprintf(why, sizeof why, "%s", c->error);
        set_error(c, "build_meshes: layer '%s': %s", v->name, why);
    }
    return ok;
}

static GDCALLINGCONV godot_variant m_build_meshes(godot_object *obj, void *md, void *ud, int n, godot_variant **a) {
    (void)obj;
    (void)md;
    (void)n;
    (void)a;
    character *c = ud;
    uint32_t count = layer_count(c);
    int built = 0;
    if (c->result == NULL) {
        set_error(c, "build_meshes: no result yet (call generate first)");
        return v_int(-1);
    }
    for (uint32_t i = 0; i < count; i++) {
        stdgen_layer_view v;
        if (!layer_view(c, "build_meshes", i, &v)) return v_int(-1);
        if (v.empty || v.index_count == 0) {
            char line[256];
            snprintf(line, sizeof line, "stdgen: layer '%s' is empty; no mesh for it", v.name);
            print_line(line);
            continue;
        }
        if (v.vertex_count > 0x7fffffffu || v.index_count > 0x7fffffffu) {
            set_error(c, "build_meshes: layer '%s' has %u vertices / %u indices, more than Godot's int arrays hold",
                      v.name, v.vertex_count, v.index_count);
            return v_int(-1);
        }
        if (!build_layer(c, &v)) return v_int(-1);
        built++;
    }
    return v_int(built);
}

static GDCALLINGCONV godot_variant m_face_info(godot_object *obj, void *md, void *ud, int n, godot_variant **a) {
    (void)obj;
    (void)md;
    (void)n;
    (void)a;
    character *c = ud;
    if (c->result == NULL) {
        set_error(c, "face_info: no result yet (call generate first)");
        return v_nil();
    }
    stdgen_gaze_view g;
    memset(&g, 0, sizeof g);
    g.struct_size = sizeof g;
    stdgen_status s = stdgen_result_gaze(c->result, &g);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_result_gaze", s);
        return v_nil();
    }
    godot_dictionary d;
    api->godot_dictionary_new(&d);
    dict_set(&d, "available", v_bool(g.available != 0));
    dict_set(&d, "reason", v_str(g.reason ? g.reason : ""));
    dict_set(&d, "eye_count", v_int(g.eye_count));
    dict_set(&d, "suggested_yaw_deg", v_real(g.suggested_yaw_deg));
    dict_set(&d, "suggested_pitch_deg", v_real(g.suggested_pitch_deg));
    godot_variant out;
    api->godot_variant_new_dictionary(&out, &d);
    api->godot_dictionary_destroy(&d);
    return out;
}

static GDCALLINGCONV godot_variant m_gaze_offset(godot_object *obj, void *md, void *ud, int num_args,
                                                godot_variant **args) {
    (void)obj;
    (void)md;
    character *c = ud;
    double yaw, pitch;
    if (c->result == NULL) {
        set_error(c, "gaze_offset: no result yet (call generate first)");
        return v_nil();
    }
    if (!real_arg(c, "gaze_offset", num_args, args, 0, "yaw_deg", &yaw) ||
        !real_arg(c, "gaze_offset", num_args, args, 1, "pitch_deg", &pitch)) {
        return v_nil();
    }
    float offset[2] = {0.0f, 0.0f};
    stdgen_status s = stdgen_gaze_offset(c->result, (float)yaw, (float)pitch, offset);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_gaze_offset", s);
        return v_nil();
    }
    godot_vector2 o;
    api->godot_vector2_new(&o, offset[0], offset[1]);
    godot_variant out;
    api->godot_variant_new_vector2(&out, &o);
    return out;
}

static GDCALLINGCONV godot_variant m_save_glb(godot_object *obj, void *md, void *ud, int num_args,
                                             godot_variant **args) {
    (void)obj;
    (void)md;
    character *c = ud;
    if (c->result == NULL) {
        set_error(c, "save_glb: no result yet (call generate first)");
        return v_bool(0);
    }
    if (num_args != 1 || api->godot_variant_get_type(args[0]) != GODOT_VARIANT_TYPE_STRING) {
        set_error(c, "save_glb: takes one String (the path), got %d arguments", num_args);
        return v_bool(0);
    }
    godot_string path = api->godot_variant_as_string(args[0]);
    godot_char_string utf8 = api->godot_string_utf8(&path);
    stdgen_status s = stdgen_result_save_glb(c->result, api->godot_char_string_get_data(&utf8));
    api->godot_char_string_destroy(&utf8);
    api->godot_string_destroy(&path);
    if (s != STDGEN_STATUS_OK) {
        set_stdgen_error(c, "stdgen_result_save_glb", s);
        return v_bool(0);
    }
    return v_bool(1);
}

/* ---- GDNative entry points (symbol_prefix "godot_" in stdgen.gdnlib) ---- */

void STDGEN_GODOT_EXPORT godot_gdnative_init(godot_gdnative_init_options *options) {
    api = options->api_struct;
    for (unsigned i = 0; i < api->num_extensions; i++) {
        if (api->extensions[i]->type == GDNATIVE_EXT_NATIVESCRIPT) {
            nsapi = (const godot_gdnative_ext_nativescript_api_struct *)api->extensions[i];
        }
    }
    /* The core API versions this Godot offers (1.0 is all this plugin uses). */
    char line[256];
    int len = snprintf(line, sizeof line, "stdgen: Godot GDNative core API");
    for (const godot_gdnative_api_struct *v = (const godot_gdnative_api_struct *)api; v && len < 200; v = v->next) {
        len += snprintf(line + len, sizeof line - (size_t)len, " %u.%u", v->version.major, v->version.minor);
    }
    print_line(line);
}

void STDGEN_GODOT_EXPORT godot_gdnative_terminate(godot_gdnative_terminate_options *options) {
    (void)options;
    api = NULL;
    nsapi = NULL;
}

static void register_method(void *handle, const char *name,
                            GDCALLINGCONV godot_variant (*fn)(godot_object *, void *, void *, int, godot_variant **)) {
    godot_instance_method m = {fn, NULL, NULL};
    godot_method_attributes attr = {GODOT_METHOD_RPC_MODE_DISABLED};
    nsapi->godot_nativescript_register_method(handle, "StdgenCharacter", name, attr, m);
}

void STDGEN_GODOT_EXPORT godot_nativescript_init(void *handle) {
    if (nsapi == NULL) {
        api->godot_print_error("stdgen: this Godot has no NativeScript API", "godot_nativescript_init", __FILE__,
                               __LINE__);
        return;
    }
    godot_instance_create_func create = {character_create, NULL, NULL};
    godot_instance_destroy_func destroy = {character_destroy, NULL, NULL};
    nsapi->godot_nativescript_register_class(handle, "StdgenCharacter", "Spatial", create, destroy);
    register_method(handle, "generate", m_generate);
    register_method(handle, "get_error", m_get_error);
    register_method(handle, "layer_count", m_layer_count);
    register_method(handle, "layer_info", m_layer_info);
    register_method(handle, "build_meshes", m_build_meshes);
    register_method(handle, "save_glb", m_save_glb);
    register_method(handle, "face_info", m_face_info);
    register_method(handle, "gaze_offset", m_gaze_offset);
}
