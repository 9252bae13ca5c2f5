//! `stdgen_result_layer_copy` and `stdgen_result_layer_copy_bounds` on hand-made layers (so every value is
//! known exactly): padded strides (padding untouched), each colour / UV / index format, both frames, both
//! windings, and every refusal (too-small buffer, 16-bit indices that do not fit, UVs or tangents the layer
//! lacks, a stride below the element size, unknown enums) named, with nothing written.
//! tests/c/copy.c does the same through C on a generated character.

mod support;

use stdgen::ffi::*;
use stdgen::field::Layer;
use stdgen::mesh::Mesh;
use stdgen::pipeline::{Character, CharacterLayer};
use support::ffi::message;

const PAD: u8 = 0xCD;

/// A unit square in the z = 0.5 plane facing +Z (two CCW triangles), with UVs when `uvs`.
fn square(uvs: bool) -> Mesh {
    let positions = vec![
        [0.0, 0.0, 0.5],
        [1.0, 0.0, 0.5],
        [1.0, 2.0, 0.5],
        [0.0, 2.0, 0.5],
    ];
    Mesh {
        normals: vec![[0.0, 0.0, 1.0]; 4],
        colors: vec![
            [0.0, 0.25, 0.5, 1.0],
            [1.0, 0.1, 0.9, 1.0],
            [0.3, 0.6, 0.002, 1.0],
            [0.5, 0.5, 0.5, 1.0],
        ],
        indices: vec![0, 1, 2, 0, 2, 3],
        uvs: if uvs {
            vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.1, 0.3]]
        } else {
            vec![]
        },
        weld: vec![],
        positions,
    }
}

fn result_of(meshes: Vec<(Layer, Mesh)>) -> *mut stdgen_result {
    let layers = meshes
        .into_iter()
        .map(|(layer, mesh)| CharacterLayer {
            layer,
            bounds: mesh.bounds(),
            mesh,
            empty: false,
            clean: Default::default(),
            simplified: Default::default(),
            atlas: None,
            textures: None,
            classes: Vec::new(),
            face_chart: None,
            lods: Vec::new(),
        })
        .collect();
    stdgen_result::new_handle(Character {
        layers,
        stats: Default::default(),
        colour_space: Default::default(),
        face: None,
    })
}

fn desc() -> stdgen_copy_desc {
    // SAFETY: all-zero is a valid copy descriptor (NULL buffers, default formats).
    let mut d: stdgen_copy_desc = unsafe { std::mem::zeroed() };
    d.struct_size = std::mem::size_of::<stdgen_copy_desc>() as u32;
    d
}

fn buffer(v: &mut [u8], stride: u32) -> stdgen_buffer {
    stdgen_buffer {
        data: v.as_mut_ptr().cast(),
        size: v.len() as u64,
        stride,
        reserved: 0,
    }
}

fn bounds(r: *const stdgen_result, layer: u32, d: &stdgen_copy_desc) -> stdgen_copy_sizes {
    // SAFETY: all-zero is a valid out-struct.
    let mut s: stdgen_copy_sizes = unsafe { std::mem::zeroed() };
    s.struct_size = std::mem::size_of::<stdgen_copy_sizes>() as u32;
    // SAFETY: live result, valid descriptor and out-struct.
    let st = unsafe { stdgen_result_layer_copy_bounds(r, layer, d, &mut s) };
    assert_eq!(st, STDGEN_STATUS_OK, "{}", message());
    s
}

fn copy(r: *const stdgen_result, layer: u32, d: &stdgen_copy_desc) -> stdgen_status {
    // SAFETY: live result; the descriptor's buffers are live slices of the sizes it states.
    unsafe { stdgen_result_layer_copy(r, layer, d) }
}

fn f32_at(b: &[u8], off: usize) -> f32 {
    f32::from_ne_bytes(b[off..off + 4].try_into().unwrap())
}

#[test]
fn padded_strides_formats_and_the_gltf_frame() {
    let m = square(true);
    let r = result_of(vec![(Layer::Body, m.clone())]);
    let mut d = desc();
    d.color_format = STDGEN_COLOR_UNORM8X4;
    d.uv_format = STDGEN_UV_F16X2;
    d.index_format = STDGEN_INDEX_AUTO;
    d.positions.stride = 20;
    d.normals.stride = 16;
    d.colors.stride = 8;
    d.uvs.stride = 6;
    let s = bounds(r, 0, &d);
    assert_eq!(
        (
            s.vertex_count,
            s.index_count,
            s.index_size,
            s.has_uvs,
            s.has_tangents
        ),
        (4, 6, 2, 1, 0)
    );
    assert_eq!(
        (
            s.positions_bytes,
            s.normals_bytes,
            s.colors_bytes,
            s.uvs_bytes,
            s.indices_bytes
        ),
        (3 * 20 + 12, 3 * 16 + 12, 3 * 8 + 4, 3 * 6 + 4, 12)
    );
    let mut pos = vec![PAD; s.positions_bytes as usize];
    let mut nrm = vec![PAD; s.normals_bytes as usize];
    let mut col = vec![PAD; s.colors_bytes as usize];
    let mut uv = vec![PAD; s.uvs_bytes as usize];
    let mut idx = vec![PAD; s.indices_bytes as usize];
    d.positions = buffer(&mut pos, 20);
    d.normals = buffer(&mut nrm, 16);
    d.colors = buffer(&mut col, 8);
    d.uvs = buffer(&mut uv, 6);
    d.indices = buffer(&mut idx, 0);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_OK, "{}", message());
    for i in 0..4 {
        for a in 0..3 {
            assert_eq!(f32_at(&pos, i * 20 + 4 * a), m.positions[i][a]);
            assert_eq!(f32_at(&nrm, i * 16 + 4 * a), m.normals[i][a]);
        }
        if i < 3 {
            assert!(pos[i * 20 + 12..i * 20 + 20].iter().all(|&b| b == PAD));
            assert!(nrm[i * 16 + 12..i * 16 + 16].iter().all(|&b| b == PAD));
            assert!(col[i * 8 + 4..i * 8 + 8].iter().all(|&b| b == PAD));
            assert!(uv[i * 6 + 4..i * 6 + 6].iter().all(|&b| b == PAD));
        }
        for c in 0..4 {
            assert_eq!(
                col[i * 8 + c],
                (m.colors[i][c] * 255.0).round() as u8,
                "vertex {i} channel {c}"
            );
        }
        for k in 0..2 {
            let h = half::f16::from_ne_bytes([uv[i * 6 + 2 * k], uv[i * 6 + 2 * k + 1]]).to_f32();
            // Half floats have 11 significant bits: within 2^-11 relative, 2^-12 absolute below 1.
            assert!(
                (h - m.uvs[i][k]).abs() <= 1.0 / 2048.0,
                "uv {i}.{k}: {h} vs {}",
                m.uvs[i][k]
            );
        }
    }
    let got: Vec<u16> = idx
        .chunks_exact(2)
        .map(|c| u16::from_ne_bytes([c[0], c[1]]))
        .collect();
    assert_eq!(got, vec![0, 1, 2, 0, 2, 3]);

    // f32 colours and UVs, u32 indices, tightly packed.
    let mut d = desc();
    let mut col = vec![PAD; 64];
    let mut uv = vec![PAD; 32];
    let mut idx = vec![PAD; 24];
    d.colors = buffer(&mut col, 0);
    d.uvs = buffer(&mut uv, 0);
    d.indices = buffer(&mut idx, 0);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_OK, "{}", message());
    for i in 0..4 {
        for c in 0..4 {
            assert_eq!(f32_at(&col, 16 * i + 4 * c), m.colors[i][c]);
        }
        for k in 0..2 {
            assert_eq!(f32_at(&uv, 8 * i + 4 * k), m.uvs[i][k]);
        }
    }
    let got: Vec<u32> = idx
        .chunks_exact(4)
        .map(|c| u32::from_ne_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(got, vec![0, 1, 2, 0, 2, 3]);
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };
}

/// (v1 - v0) x (v2 - v0) of every triangle, dotted with the first vertex's normal.
fn facing(pos: &[f32], nrm: &[f32], idx: &[u32]) -> Vec<f32> {
    let p = |i: u32| {
        [
            pos[3 * i as usize],
            pos[3 * i as usize + 1],
            pos[3 * i as usize + 2],
        ]
    };
    idx.chunks_exact(3)
        .map(|t| {
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let x = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            let n = &nrm[3 * t[0] as usize..3 * t[0] as usize + 3];
            x[0] * n[0] + x[1] * n[1] + x[2] * n[2]
        })
        .collect()
}

fn copy_all(r: *const stdgen_result, frame: u32, winding: u32) -> (Vec<f32>, Vec<f32>, Vec<u32>) {
    let mut pos = vec![0f32; 12];
    let mut nrm = vec![0f32; 12];
    let mut idx = vec![0u32; 6];
    let mut d = desc();
    d.frame = frame;
    d.winding = winding;
    d.positions = buffer(bytemuck::cast_slice_mut(&mut pos), 0);
    d.normals = buffer(bytemuck::cast_slice_mut(&mut nrm), 0);
    d.indices = buffer(bytemuck::cast_slice_mut(&mut idx), 0);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_OK, "{}", message());
    (pos, nrm, idx)
}

#[test]
fn frames_and_windings() {
    let m = square(false);
    let r = result_of(vec![(Layer::Cloth, m.clone())]);
    let (pos, nrm, idx) = copy_all(r, STDGEN_FRAME_GLTF, STDGEN_WINDING_CCW);
    assert!(
        facing(&pos, &nrm, &idx).iter().all(|&f| f > 0.0),
        "glTF CCW front faces"
    );
    assert_eq!(STDGEN_FRAME_GODOT, STDGEN_FRAME_GLTF);

    let (_, _, cw) = copy_all(r, STDGEN_FRAME_GLTF, STDGEN_WINDING_CW);
    assert_eq!(cw, vec![0, 2, 1, 0, 3, 2]);
    assert!(
        facing(&pos, &nrm, &cw).iter().all(|&f| f < 0.0),
        "CW reverses the faces"
    );

    // Unreal: (x, y, z) metres -> (100 z, -100 x, 100 y) centimetres; up is +Z, the character faces +X.
    let (upos, unrm, uidx) = copy_all(r, STDGEN_FRAME_UNREAL, STDGEN_WINDING_CW);
    for i in 0..4 {
        let p = m.positions[i];
        assert_eq!(
            &upos[3 * i..3 * i + 3],
            &[100.0 * p[2], -100.0 * p[0], 100.0 * p[1]]
        );
        assert_eq!(
            &unrm[3 * i..3 * i + 3],
            &[1.0, 0.0, 0.0],
            "facing +Z becomes facing +X"
        );
    }
    // glTF's height (y = 2 m) is Unreal's z = 200 cm.
    assert_eq!(upos[3 * 2 + 2], 200.0);
    // The mapping mirrors, so with CW the right-handed cross product again points along the normal: the
    // front faces Unreal's left-handed renderer expects (clockwise seen from the front).
    assert!(facing(&upos, &unrm, &uidx).iter().all(|&f| f > 0.0));
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };
}

#[test]
fn refusals_are_named_and_write_nothing() {
    let mut big = Mesh {
        positions: vec![[0.0; 3]; 70_000],
        normals: vec![[0.0, 1.0, 0.0]; 70_000],
        colors: vec![[1.0; 4]; 70_000],
        indices: vec![0, 1, 69_999],
        ..Default::default()
    };
    big.uvs.clear();
    let r = result_of(vec![(Layer::Body, square(false)), (Layer::Hair, big)]);
    let mut pos = vec![PAD; 48];
    let mut small = vec![PAD; 47];
    let mut idx = vec![PAD; 24];

    // Positions fit, indices do not: nothing at all is written.
    let mut d = desc();
    d.positions = buffer(&mut pos, 0);
    d.indices = buffer(&mut small[..23], 0);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_BUFFER_TOO_SMALL);
    let msg = message();
    assert!(
        msg.contains("copy.indices.size = 23 bytes is less than the 24 needed"),
        "{msg}"
    );
    assert!(pos.iter().all(|&b| b == PAD) && small.iter().all(|&b| b == PAD));
    d.indices = stdgen_buffer {
        data: std::ptr::null_mut(),
        size: 0,
        stride: 0,
        reserved: 0,
    };
    d.positions = buffer(&mut small, 12);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_BUFFER_TOO_SMALL);
    assert!(message().contains("copy.positions.size = 47 bytes is less than the 48 needed"));

    // A stride below the element size.
    let mut d = desc();
    d.positions = buffer(&mut pos, 8);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("copy.positions.stride = 8 is less than the element size, 12 bytes"));

    // 16-bit indices for 70000 vertices; AUTO picks 32 bits instead.
    let mut d = desc();
    d.index_format = STDGEN_INDEX_U16;
    d.indices = buffer(&mut idx, 0);
    assert_eq!(copy(r, 1, &d), STDGEN_STATUS_FORMAT_UNSUPPORTED);
    let msg = message();
    assert!(msg.contains("layer 'hair' has 70000 vertices"), "{msg}");
    assert!(idx.iter().all(|&b| b == PAD));
    d.index_format = STDGEN_INDEX_AUTO;
    assert_eq!(bounds(r, 1, &d).index_size, 4);
    assert_eq!(copy(r, 1, &d), STDGEN_STATUS_OK, "{}", message());
    assert_eq!(bytemuck::cast_slice::<u8, u32>(&idx[..12]), &[0, 1, 69_999]);

    // UVs and tangents the layer does not have.
    let mut d = desc();
    d.uvs = buffer(&mut pos, 0);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_FORMAT_UNSUPPORTED);
    assert!(message().contains("copy.uvs: layer 'body' has no texture coordinates"));
    let mut d = desc();
    d.tangents = buffer(&mut pos, 0);
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_FORMAT_UNSUPPORTED);
    assert!(message().contains("copy.tangents: layer 'body' has no tangents"));
    assert!(pos.iter().all(|&b| b == PAD));

    // Unknown enums, a bad layer index, a too-small descriptor.
    for (field, value, needle) in [
        (0, 2, "copy.frame = 2"),
        (1, 5, "copy.winding = 5"),
        (2, 3, "copy.index_format = 3"),
        (3, 2, "copy.color_format = 2"),
        (4, 9, "copy.uv_format = 9"),
    ] {
        let mut d = desc();
        *[
            &mut d.frame,
            &mut d.winding,
            &mut d.index_format,
            &mut d.color_format,
            &mut d.uv_format,
        ][field] = value;
        assert_eq!(copy(r, 0, &d), STDGEN_STATUS_INVALID_ARGUMENT);
        assert!(message().contains(needle), "{} lacks {needle}", message());
    }
    assert_eq!(copy(r, 2, &desc()), STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("layer index 2 out of range (the result has 2 layers)"));
    let mut d = desc();
    d.struct_size = STDGEN_COPY_DESC_SIZE_V2 - 1;
    assert_eq!(copy(r, 0, &d), STDGEN_STATUS_STRUCT_SIZE);
    assert!(message().contains("minimum size of stdgen_copy_desc, 168"));
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };
}
