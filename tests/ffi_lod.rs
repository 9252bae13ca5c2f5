//! Levels of detail through the C ABI on a generated reference character (lavapipe, validation on):
//! `stdgen_result_lod_count`, `stdgen_result_layer_lod` (level 0 is the layer view's own indices; levels
//! decrease, stay in range, carry their ratio, error and decreasing screen coverage), the copy-out's `lod`
//! selector (a level's indices in 16 bits and clockwise; an old-size descriptor copies level 0), and the
//! refusals: out-of-range levels and layers and bad descriptor fields are named errors with nothing
//! written; a generate descriptor of the old size gets no levels.

mod support;

use stdgen::ffi::*;
use support::ffi::{context, message};

fn desc(grid: [u32; 3]) -> stdgen_generate_desc {
    // SAFETY: all-zero is a valid generate descriptor (defaults).
    let zero: stdgen_generate_desc = unsafe { std::mem::zeroed() };
    stdgen_generate_desc {
        struct_size: std::mem::size_of::<stdgen_generate_desc>() as u32,
        grid_x: grid[0],
        grid_y: grid[1],
        grid_z: grid[2],
        layers: STDGEN_LAYER_BODY | STDGEN_LAYER_HAIR,
        triangles: [3000; 5],
        ..zero
    }
}

fn generate(ctx: *mut stdgen_context, d: &stdgen_generate_desc) -> Result<*mut stdgen_result, u32> {
    let mut out = std::ptr::null_mut();
    // SAFETY: live context, valid descriptor and out pointer.
    let st = unsafe { stdgen_generate_reference(ctx, d, &mut out) };
    if st == 0 {
        Ok(out)
    } else {
        assert!(out.is_null());
        Err(st)
    }
}

fn lod_count(r: *const stdgen_result, layer: u32) -> u32 {
    let mut n = 0;
    // SAFETY: live result, writable count.
    let st = unsafe { stdgen_result_lod_count(r, layer, &mut n) };
    assert_eq!(st, 0, "{}", message());
    n
}

fn lod_view(r: *const stdgen_result, layer: u32, lod: u32) -> (u32, stdgen_lod_view) {
    // SAFETY: all-zero is valid for the view; the library fills it.
    let mut v: stdgen_lod_view = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_lod_view>() as u32;
    // SAFETY: live result, writable view.
    let st = unsafe { stdgen_result_layer_lod(r, layer, lod, &mut v) };
    (st, v)
}

fn layer_view(r: *const stdgen_result, layer: u32) -> stdgen_layer_view {
    // SAFETY: all-zero is valid for the view; the library fills it.
    let mut v: stdgen_layer_view = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_layer_view>() as u32;
    // SAFETY: live result, writable view.
    let st = unsafe { stdgen_result_layer(r, layer, &mut v) };
    assert_eq!(st, 0, "{}", message());
    v
}

fn indices(v: &stdgen_lod_view) -> &[u32] {
    // SAFETY: the view's pointer holds index_count indices while the result lives.
    unsafe { std::slice::from_raw_parts(v.indices, v.index_count as usize) }
}

fn copy_desc() -> stdgen_copy_desc {
    // SAFETY: all-zero is a valid copy descriptor (NULL buffers, default formats).
    let mut d: stdgen_copy_desc = unsafe { std::mem::zeroed() };
    d.struct_size = std::mem::size_of::<stdgen_copy_desc>() as u32;
    d
}

/// Copies the indices of `d.lod` of `layer` as u16, returns them (or the status and the untouched buffer).
fn copy_indices(r: *const stdgen_result, layer: u32, mut d: stdgen_copy_desc) -> (u32, Vec<u16>) {
    d.index_format = STDGEN_INDEX_U16;
    // SAFETY: all-zero is valid for the sizes; the library fills them.
    let mut s: stdgen_copy_sizes = unsafe { std::mem::zeroed() };
    s.struct_size = std::mem::size_of::<stdgen_copy_sizes>() as u32;
    // SAFETY: live result, valid descriptor, writable sizes.
    let st = unsafe { stdgen_result_layer_copy_bounds(r, layer, &d, &mut s) };
    let n = if st == 0 { s.index_count as usize } else { 64 };
    let mut buf = vec![0xABCDu16; n];
    d.indices.data = buf.as_mut_ptr().cast();
    d.indices.size = (n * 2) as u64;
    if st != 0 {
        // The copy itself must refuse as well, writing nothing.
        // SAFETY: live result, valid descriptor whose buffer holds `size` bytes.
        let st2 = unsafe { stdgen_result_layer_copy(r, layer, &d) };
        assert_eq!(st2, st, "{}", message());
        return (st, buf);
    }
    // SAFETY: as above.
    let st = unsafe { stdgen_result_layer_copy(r, layer, &d) };
    (st, buf)
}

#[test]
fn ffi_lod_views_and_copy_out() {
    let ctx = context();
    let mut d = desc([48, 48, 72]);
    d.lod_count = 2;
    let r = generate(ctx, &d).unwrap_or_else(|st| panic!("{st}: {}", message()));
    for layer in 0..2 {
        assert_eq!(lod_count(r, layer), 3);
        let lv = layer_view(r, layer);
        let (st, l0) = lod_view(r, layer, 0);
        assert_eq!(st, 0, "{}", message());
        assert_eq!(
            l0.struct_size as usize,
            std::mem::size_of::<stdgen_lod_view>()
        );
        assert_eq!((l0.index_count, l0.indices), (lv.index_count, lv.indices));
        assert_eq!((l0.error, l0.screen_coverage, l0.ratio), (0.0, 1.0, 1.0));
        let mut prev = l0;
        for (k, ratio) in [(1u32, 0.5f32), (2, 0.25)] {
            let (st, v) = lod_view(r, layer, k);
            assert_eq!(st, 0, "{}", message());
            assert_eq!((v.lod, v.ratio), (k, ratio));
            assert_eq!(v.index_count, 3 * v.triangle_count);
            assert!(
                v.triangle_count > 0 && v.triangle_count < prev.triangle_count,
                "layer {layer} LOD{k}: {} triangles after {}",
                v.triangle_count,
                prev.triangle_count
            );
            assert!(
                v.triangle_count as f32 <= 2.0 * ratio * l0.triangle_count as f32,
                "layer {layer} LOD{k}: {} of {}",
                v.triangle_count,
                l0.triangle_count
            );
            assert!(v.error > 0.0 && v.error.is_finite(), "{v:?}");
            assert!(
                v.screen_coverage > 0.0 && v.screen_coverage <= prev.screen_coverage,
                "{v:?} after {prev:?}"
            );
            let idx = indices(&v);
            assert!(idx.iter().all(|&i| i < lv.vertex_count));
            // The copy: this level's indices in 16 bits, clockwise.
            let mut cd = copy_desc();
            cd.lod = k;
            cd.winding = STDGEN_WINDING_CW;
            let (st, got) = copy_indices(r, layer, cd);
            assert_eq!(st, 0, "{}", message());
            let want: Vec<u16> = idx
                .chunks_exact(3)
                .flat_map(|t| [t[0], t[2], t[1]].map(|i| i as u16))
                .collect();
            assert_eq!(got, want, "layer {layer} LOD{k}");
            prev = v;
        }
        // A descriptor of the old size ends before `lod`: level 0, whatever the bytes after it hold.
        let mut old = copy_desc();
        old.struct_size = STDGEN_COPY_DESC_SIZE_V2;
        old.lod = 2;
        let (st, got) = copy_indices(r, layer, old);
        assert_eq!(st, 0, "{}", message());
        assert_eq!(got.len(), l0.index_count as usize);
        assert!(got.iter().zip(indices(&l0)).all(|(&a, &b)| a as u32 == b));
    }
    // Refusals: named, nothing written.
    let (st, v) = lod_view(r, 1, 3);
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    let m = message();
    assert!(m.contains("lod 3") && m.contains("'hair'"), "{m}");
    assert_eq!((v.index_count, v.indices), (0, std::ptr::null()));
    let (st, _) = lod_view(r, 2, 0);
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("layer index 2"), "{}", message());
    let mut n = 77;
    // SAFETY: live result, writable count.
    let st = unsafe { stdgen_result_lod_count(r, 9, &mut n) };
    assert_eq!((st, n), (STDGEN_STATUS_INVALID_ARGUMENT, 77));
    // SAFETY: a NULL count is refused before anything is written.
    let st = unsafe { stdgen_result_lod_count(r, 0, std::ptr::null_mut()) };
    assert_eq!(st, STDGEN_STATUS_NULL_POINTER);
    let mut cd = copy_desc();
    cd.lod = 5;
    let (st, buf) = copy_indices(r, 0, cd);
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("lod 5"), "{}", message());
    assert!(buf.iter().all(|&x| x == 0xABCD), "nothing written");
    // SAFETY: r came from stdgen_generate_reference and is released once.
    unsafe { stdgen_result_destroy(r) };

    // Bad level options are named and nothing is generated.
    type Edit = fn(&mut stdgen_generate_desc);
    let cases: [(Edit, &str); 4] = [
        (|d| d.lod_count = 9, "desc.lod_count = 9"),
        (
            |d| {
                d.lod_count = 2;
                d.lod_ratios[..2].copy_from_slice(&[0.5, 0.6]);
            },
            "LOD 2 ratio 0.6",
        ),
        (
            |d| {
                d.lod_count = 1;
                d.lod_ratios[3] = 0.1;
            },
            "desc.lod_ratios[3] = 0.1",
        ),
        (
            |d| {
                d.lod_count = 1;
                d.lod_ratios[0] = 1.5;
            },
            "LOD 1 ratio 1.5",
        ),
    ];
    for (edit, needle) in cases {
        let mut d = desc([16, 16, 24]);
        edit(&mut d);
        let st = generate(ctx, &d).unwrap_err();
        assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
        assert!(message().contains(needle), "{needle}: {}", message());
    }
    // A generate descriptor of the size before the level fields: no extra levels.
    let mut d = desc([16, 16, 24]);
    d.lod_count = 2;
    d.struct_size = std::mem::offset_of!(stdgen_generate_desc, lod_count) as u32;
    let r = generate(ctx, &d).unwrap_or_else(|st| panic!("{st}: {}", message()));
    assert_eq!(lod_count(r, 0), 1);
    // SAFETY: released once each.
    unsafe {
        stdgen_result_destroy(r);
        stdgen_context_destroy(ctx);
    }
}
