//! The C ABI's engine-ready parts on hand-made layers (every value known exactly, no GPU): texture views
//! (count, size, row stride, format, colour space, kind, layer, texels equal to the Rust side, an
//! out-of-range index named), the grown layer view (tangents, weld, texture indices; an old-size view
//! filled only to `STDGEN_LAYER_VIEW_SIZE_V2`), and the tangent copy-out in both frames, with the
//! bitangent rule checked in the Unreal frame. The generation options' refusals go through a real context
//! (no generation runs: they are refused before). tests/c/textures.c does the same from C on a generated
//! character.

mod support;

use stdgen::ffi::*;
use stdgen::field::Layer;
use stdgen::mesh::Mesh;
use stdgen::pipeline::bake::{Image, LayerTextures};
use stdgen::pipeline::{Character, CharacterLayer};
use support::ffi::{context, message};

const PAD: u8 = 0xCD;

fn image(w: u32, h: u32, seed: u8) -> Image {
    Image {
        width: w,
        height: h,
        rgba: (0..w * h * 4)
            .map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed))
            .collect(),
    }
}

/// A quad with UVs, a weld array and (when `textured`) tangents with both handedness signs and 5 x 3
/// textures.
fn quad(textured: bool) -> (Mesh, Option<LayerTextures>) {
    let m = Mesh {
        positions: vec![
            [0.0, 0.0, 0.5],
            [1.0, 0.0, 0.5],
            [1.0, 2.0, 0.5],
            [0.0, 2.0, 0.5],
        ],
        normals: vec![
            [0.0, 0.0, 1.0],
            [0.0, 0.6, 0.8],
            [0.6, 0.0, 0.8],
            [0.0, 0.0, 1.0],
        ],
        colors: vec![[0.5; 4]; 4],
        indices: vec![0, 1, 2, 0, 2, 3],
        uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
        weld: vec![0, 1, 2, 0],
    };
    let t = textured.then(|| LayerTextures {
        base_color: image(5, 3, 1),
        normal: image(5, 3, 2),
        tangents: vec![
            [1.0, 0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, -1.0],
            [0.0, 1.0, 0.0, 1.0],
            [0.8, 0.0, -0.6, -1.0],
        ],
        coverage: vec![1; 15],
        classes: vec![2; 15],
        stats: Default::default(),
    });
    (m, t)
}

/// body: textured; cloth: UVs but no textures; hair: textured.
fn result() -> (*mut stdgen_result, Vec<CharacterLayer>) {
    let layers: Vec<CharacterLayer> = [
        (Layer::Body, true),
        (Layer::Cloth, false),
        (Layer::Hair, true),
    ]
    .into_iter()
    .map(|(layer, textured)| {
        let (mesh, textures) = quad(textured);
        CharacterLayer {
            layer,
            bounds: mesh.bounds(),
            mesh,
            empty: false,
            clean: Default::default(),
            simplified: Default::default(),
            atlas: None,
            textures,
            classes: Vec::new(),
            face_chart: None,
            lods: Vec::new(),
        }
    })
    .collect();
    let r = stdgen_result::new_handle(Character {
        layers: layers.clone(),
        stats: Default::default(),
        colour_space: Default::default(),
        face: None,
    });
    (r, layers)
}

fn texture(r: *const stdgen_result, i: u32) -> Result<stdgen_texture_view, stdgen_status> {
    // SAFETY: all-zero is a valid out-struct.
    let mut v: stdgen_texture_view = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_texture_view>() as u32;
    // SAFETY: live result, valid out-struct.
    match unsafe { stdgen_result_texture(r, i, &mut v) } {
        STDGEN_STATUS_OK => Ok(v),
        s => Err(s),
    }
}

fn layer_view(r: *const stdgen_result, i: u32) -> stdgen_layer_view {
    // SAFETY: all-zero is a valid out-struct.
    let mut v: stdgen_layer_view = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_layer_view>() as u32;
    // SAFETY: live result, valid out-struct.
    let st = unsafe { stdgen_result_layer(r, i, &mut v) };
    assert_eq!(st, STDGEN_STATUS_OK, "{}", message());
    v
}

#[test]
fn texture_views_are_the_layers_images() {
    let (r, layers) = result();
    let mut n = 0;
    // SAFETY: live result.
    assert_eq!(unsafe { stdgen_result_texture_count(r, &mut n) }, 0);
    assert_eq!(n, 4, "base colour + normal map of body and hair");
    let mut seen = Vec::new();
    for i in 0..n {
        let v = texture(r, i).unwrap();
        assert_eq!(
            v.struct_size as usize,
            std::mem::size_of::<stdgen_texture_view>()
        );
        assert_eq!((v.width, v.height, v.row_stride), (5, 3, 20));
        assert_eq!(v.format, STDGEN_TEXTURE_FORMAT_RGBA8);
        let t = layers[v.layer as usize].textures.as_ref().unwrap();
        let (img, space) = match v.kind {
            STDGEN_TEXTURE_BASE_COLOR => (&t.base_color, STDGEN_COLOR_SPACE_SRGB),
            STDGEN_TEXTURE_NORMAL => (&t.normal, STDGEN_COLOR_SPACE_LINEAR),
            k => panic!("unknown kind {k}"),
        };
        assert_eq!(v.color_space, space);
        // SAFETY: height * row_stride bytes per the header, borrowed from the live result.
        let px = unsafe { std::slice::from_raw_parts(v.pixels, 60) };
        assert_eq!(px, img.rgba.as_slice(), "texture {i}'s texels");
        // The layer view names the same texture.
        let lv = layer_view(r, v.layer);
        let want = match v.kind {
            STDGEN_TEXTURE_BASE_COLOR => lv.base_color_texture,
            _ => lv.normal_texture,
        };
        assert_eq!(want, i);
        seen.push((v.layer, v.kind));
    }
    assert_eq!(
        seen,
        [
            (0, STDGEN_TEXTURE_BASE_COLOR),
            (0, STDGEN_TEXTURE_NORMAL),
            (2, STDGEN_TEXTURE_BASE_COLOR),
            (2, STDGEN_TEXTURE_NORMAL)
        ]
    );
    // Out of range: named, nothing written.
    let mut v = [PAD; 48];
    v[..4].copy_from_slice(&40u32.to_ne_bytes());
    // SAFETY: 48 writable bytes, struct_size 40.
    let st = unsafe { stdgen_result_texture(r, 4, v.as_mut_ptr().cast()) };
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(
        message().contains("texture index 4 out of range (the result has 4 textures)"),
        "{}",
        message()
    );
    assert!(
        v[4..].iter().all(|&b| b == PAD),
        "a refused call wrote the view"
    );
    // Too small a view, NULLs.
    v[..4].copy_from_slice(&(STDGEN_TEXTURE_VIEW_SIZE_V2 - 1).to_ne_bytes());
    // SAFETY: as above.
    let st = unsafe { stdgen_result_texture(r, 0, v.as_mut_ptr().cast()) };
    assert_eq!(st, STDGEN_STATUS_STRUCT_SIZE);
    assert!(message().contains("minimum size of stdgen_texture_view, 40"));
    // SAFETY: NULL arguments are refused by name.
    unsafe {
        assert_eq!(
            stdgen_result_texture_count(r, std::ptr::null_mut()),
            STDGEN_STATUS_NULL_POINTER
        );
        assert_eq!(
            stdgen_result_texture(std::ptr::null(), 0, std::ptr::null_mut()),
            STDGEN_STATUS_NULL_POINTER
        );
        assert!(message().contains("result is NULL"));
        assert_eq!(
            stdgen_result_texture(r, 0, std::ptr::null_mut()),
            STDGEN_STATUS_NULL_POINTER
        );
        stdgen_result_destroy(r);
    }
}

#[test]
fn the_grown_layer_view_and_an_old_sized_one() {
    let (r, layers) = result();
    let v = layer_view(r, 0);
    assert_eq!(
        v.struct_size as usize,
        std::mem::size_of::<stdgen_layer_view>()
    );
    assert_eq!((v.has_uvs, v.has_textures), (1, 1));
    assert_eq!((v.base_color_texture, v.normal_texture), (0, 1));
    // SAFETY: vertex_count * 4 floats and vertex_count u32 per the header.
    let (t, w) = unsafe {
        (
            std::slice::from_raw_parts(v.tangents, 16),
            std::slice::from_raw_parts(v.weld, 4),
        )
    };
    assert_eq!(
        t,
        layers[0]
            .textures
            .as_ref()
            .unwrap()
            .tangents
            .concat()
            .as_slice()
    );
    assert_eq!(w, &[0, 1, 2, 0]);
    // UVs but no textures: weld, no tangents, no texture indices.
    let v = layer_view(r, 1);
    assert_eq!((v.has_uvs, v.has_textures), (1, 0));
    assert!(v.tangents.is_null() && !v.weld.is_null());
    assert_eq!(
        (v.base_color_texture, v.normal_texture),
        (STDGEN_NO_TEXTURE, STDGEN_NO_TEXTURE)
    );
    assert_eq!(STDGEN_NO_TEXTURE, u32::MAX);
    let v = layer_view(r, 2);
    assert_eq!((v.base_color_texture, v.normal_texture), (2, 3));
    // A caller built against the first ABI 2 header: filled to its 96 bytes, nothing past them.
    let mut old = [PAD; 128];
    old[..4].copy_from_slice(&STDGEN_LAYER_VIEW_SIZE_V2.to_ne_bytes());
    // SAFETY: 128 writable bytes, struct_size 96.
    let st = unsafe { stdgen_result_layer(r, 0, old.as_mut_ptr().cast()) };
    assert_eq!(st, STDGEN_STATUS_OK, "{}", message());
    assert_eq!(&old[..4], &96u32.to_ne_bytes());
    assert!(
        old[96..].iter().all(|&b| b == PAD),
        "wrote past an old caller's view"
    );
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[test]
fn tangents_copy_in_both_frames_and_keep_the_bitangent() {
    let (r, layers) = result();
    let l = &layers[0];
    let tan = &l.textures.as_ref().unwrap().tangents;
    // SAFETY: all-zero is a valid copy descriptor.
    let mut d: stdgen_copy_desc = unsafe { std::mem::zeroed() };
    d.struct_size = std::mem::size_of::<stdgen_copy_desc>() as u32;
    d.tangents.stride = 20;
    // SAFETY: all-zero is a valid out-struct.
    let mut s: stdgen_copy_sizes = unsafe { std::mem::zeroed() };
    s.struct_size = std::mem::size_of::<stdgen_copy_sizes>() as u32;
    // SAFETY: live result, valid structs.
    assert_eq!(
        unsafe { stdgen_result_layer_copy_bounds(r, 0, &d, &mut s) },
        0
    );
    assert_eq!((s.has_tangents, s.tangents_bytes), (1, 3 * 20 + 16));
    let mut tb = vec![PAD; 76];
    let mut nb = vec![PAD; 48];
    for frame in [STDGEN_FRAME_GLTF, STDGEN_FRAME_UNREAL] {
        d.frame = frame;
        tb.fill(PAD);
        d.tangents.data = tb.as_mut_ptr().cast();
        d.tangents.size = tb.len() as u64 - 1;
        // SAFETY: live result; buffers are live slices of the sizes stated.
        assert_eq!(
            unsafe { stdgen_result_layer_copy(r, 0, &d) },
            STDGEN_STATUS_BUFFER_TOO_SMALL
        );
        assert!(message().contains("copy.tangents.size = 75 bytes is less than the 76 needed"));
        assert!(tb.iter().all(|&b| b == PAD));
        d.tangents.size = tb.len() as u64;
        d.normals.data = nb.as_mut_ptr().cast();
        d.normals.size = nb.len() as u64;
        // SAFETY: as above.
        assert_eq!(
            unsafe { stdgen_result_layer_copy(r, 0, &d) },
            0,
            "{}",
            message()
        );
        for i in 0..4 {
            let got: Vec<f32> = (0..4)
                .map(|k| f32::from_ne_bytes(tb[i * 20 + 4 * k..][..4].try_into().unwrap()))
                .collect();
            let n: Vec<f32> = (0..3)
                .map(|k| f32::from_ne_bytes(nb[i * 12 + 4 * k..][..4].try_into().unwrap()))
                .collect();
            let [x, y, z, w] = tan[i];
            if frame == STDGEN_FRAME_GLTF {
                assert_eq!(got, [x, y, z, w]);
            } else {
                assert_eq!(got, [z, -x, y, -w], "vertex {i}: xyz as normals, w negated");
                // The bitangent the engine computes, cross(n', t') * w', is the glTF bitangent mapped.
                let b = cross(l.mesh.normals[i], [x, y, z]).map(|c| c * w);
                let want = [b[2], -b[0], b[1]];
                let have = cross([n[0], n[1], n[2]], [got[0], got[1], got[2]]).map(|c| c * got[3]);
                for k in 0..3 {
                    assert!(
                        (want[k] - have[k]).abs() < 1e-6,
                        "vertex {i}: bitangent {have:?} != {want:?}"
                    );
                }
            }
            if i < 3 {
                assert!(
                    tb[i * 20 + 16..i * 20 + 20].iter().all(|&b| b == PAD),
                    "stride padding"
                );
            }
        }
    }
    // A layer without textures: tangents refused by name.
    // SAFETY: as above.
    assert_eq!(
        unsafe { stdgen_result_layer_copy(r, 1, &d) },
        STDGEN_STATUS_FORMAT_UNSUPPORTED
    );
    assert!(message().contains("copy.tangents: layer 'cloth' has no tangents"));
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };
}

#[test]
fn absurd_generation_options_are_named_and_nothing_is_generated() {
    let ctx = context();
    // SAFETY: all-zero is a valid generate descriptor (defaults).
    let zero: stdgen_generate_desc = unsafe { std::mem::zeroed() };
    let base = stdgen_generate_desc {
        struct_size: std::mem::size_of::<stdgen_generate_desc>() as u32,
        grid_x: 16,
        grid_y: 16,
        grid_z: 24,
        ..zero
    };
    type Edit = fn(&mut stdgen_generate_desc);
    let cases: [(Edit, &str); 11] = [
        (
            |d| d.texture_size = 3,
            "texture size 3 is out of range (16..=4096 texels)",
        ),
        (
            |d| d.texture_size = 5000,
            "texture size 5000 is out of range",
        ),
        (
            |d| d.min_island_voxels = -1.0,
            "desc.min_island_voxels = -1 must be a finite number >= 0",
        ),
        (
            |d| d.min_island_voxels = f32::NAN,
            "desc.min_island_voxels = NaN",
        ),
        (
            |d| d.triangles[3] = 2,
            "desc.triangles[3] (cloth) = 2 is too small",
        ),
        (
            |d| {
                d.texture_size = 64;
                d.texture_gutter = 3
            },
            "texture gutter of 3 texels is out of range (4..=64)",
        ),
        (
            |d| d.texture_gutter = 8,
            "desc.texture_gutter = 8 without a texture_size",
        ),
        (
            |d| d.flags = STDGEN_GENERATE_NO_TEXTURES,
            "STDGEN_GENERATE_NO_TEXTURES without a texture_size",
        ),
        (
            |d| {
                d.flags = STDGEN_GENERATE_KEEP_ISLANDS;
                d.min_island_voxels = 3.0
            },
            "desc.min_island_voxels = 3 with STDGEN_GENERATE_KEEP_ISLANDS",
        ),
        (|d| d.flags = 1 << 7, "flags = 0x80 has unknown bits 0x80"),
        (
            |d| {
                d.texture_size = 64;
                d.triangles[2] = 1
            },
            "desc.triangles[2] (body) = 1",
        ),
    ];
    for (edit, needle) in cases {
        let mut d = base;
        edit(&mut d);
        let mut out = std::ptr::null_mut();
        // SAFETY: live context, valid descriptor and out pointer.
        let st = unsafe { stdgen_generate_reference(ctx, &d, &mut out) };
        assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT, "{needle}");
        assert!(
            message().contains(needle),
            "'{}' lacks '{needle}'",
            message()
        );
        assert!(out.is_null(), "{needle}: a result was written");
        // A job is refused at submission, by the same name.
        let mut job = std::ptr::null_mut();
        // SAFETY: as above.
        let st = unsafe { stdgen_job_submit_reference(ctx, &d, &mut job) };
        assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT, "job: {needle}");
        assert!(
            message().contains(needle),
            "job: '{}' lacks '{needle}'",
            message()
        );
        assert!(job.is_null());
    }
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_context_destroy(ctx) };
}
