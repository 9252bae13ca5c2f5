//! The bake's kernels against their CPU references on odd sizes, with a fixed seed:
//! `texture_bake` (UV rasterisation with the top-left rule + resolve), `jump_flood`, `push_pull`.
// Test loops index several arrays by texel, as the kernels do.
#![allow(clippy::needless_range_loop)]

mod support;

use stdgen::gpu::Gpu;
use stdgen::kernels::cpu::texture_bake::{self as cpu_bake, Texel, NONE};
use stdgen::kernels::cpu::{jump_flood as cpu_jfa, push_pull as cpu_pp};
use stdgen::kernels::{jump_flood, push_pull, texture_bake};
use support::gpu::{with_gpu, Rng};

/// A mesh of random non-overlapping UV triangles: a jittered grid, each cell split along a random diagonal,
/// some cells left out (holes and chart borders), some triangles with reversed index order (negative UV
/// winding), and some grid vertices snapped exactly onto texel centres (ties for the top-left rule).
struct UvMesh {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    uvs: Vec<[f32; 2]>,
    indices: Vec<u32>,
}

fn uv_mesh(size: [u32; 2], cells: [usize; 2], seed: u64) -> UvMesh {
    let mut rng = Rng(seed);
    let [cx, cy] = cells;
    let mut uvs = Vec::new();
    for j in 0..=cy {
        for i in 0..=cx {
            let step = [0.9 / cx as f32, 0.9 / cy as f32];
            let jitter = |r: &mut Rng, k: usize, n: usize, s: f32| {
                if k == 0 || k == n {
                    0.0
                } else {
                    r.uniform(-0.3, 0.3) * s
                }
            };
            let mut u = 0.05 + i as f32 * step[0] + jitter(&mut rng, i, cx, step[0]);
            let mut v = 0.05 + j as f32 * step[1] + jitter(&mut rng, j, cy, step[1]);
            if rng.next_u64() % 4 == 0 {
                u = ((u * size[0] as f32).floor() + 0.5) / size[0] as f32;
                v = ((v * size[1] as f32).floor() + 0.5) / size[1] as f32;
            }
            uvs.push([u, v]);
        }
    }
    let n = uvs.len();
    let positions: Vec<[f32; 3]> = (0..n)
        .map(|_| [0, 1, 2].map(|_| rng.uniform(-1.0, 1.0)))
        .collect();
    let normals: Vec<[f32; 3]> = (0..n)
        .map(|_| [0, 1, 2].map(|_| rng.uniform(-1.0, 1.0)))
        .collect();
    let mut indices = Vec::new();
    let id = |i: usize, j: usize| (j * (cx + 1) + i) as u32;
    for j in 0..cy {
        for i in 0..cx {
            if rng.next_u64() % 6 == 0 {
                continue;
            }
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            let tris = if rng.next_u64() % 2 == 0 {
                [[a, b, c], [a, c, d]]
            } else {
                [[a, b, d], [b, c, d]]
            };
            for t in tris {
                if rng.next_u64() % 3 == 0 {
                    indices.extend([t[0], t[2], t[1]]);
                } else {
                    indices.extend(t);
                }
            }
        }
    }
    UvMesh {
        positions,
        normals,
        uvs,
        indices,
    }
}

/// Distance in texels from the centre of texel `k` to the nearest edge of any triangle.
fn edge_distance(m: &UvMesh, size: [u32; 2], k: usize) -> f32 {
    let p = [
        (k as u32 % size[0]) as f32 + 0.5,
        (k as u32 / size[0]) as f32 + 0.5,
    ];
    let tex = |v: u32| {
        let uv = m.uvs[v as usize];
        [uv[0] * size[0] as f32, uv[1] * size[1] as f32]
    };
    let mut best = f32::INFINITY;
    for t in m.indices.chunks(3) {
        for e in 0..3 {
            let (a, b) = (tex(t[e]), tex(t[(e + 1) % 3]));
            let d = [b[0] - a[0], b[1] - a[1]];
            let l2 = d[0] * d[0] + d[1] * d[1];
            let s = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0);
            let q = [a[0] + s * d[0] - p[0], a[1] + s * d[1] - p[1]];
            best = best.min((q[0] * q[0] + q[1] * q[1]).sqrt());
        }
    }
    best
}

fn gpu_cover_and_resolve(
    gpu: &Gpu,
    m: &UvMesh,
    size: [u32; 2],
    gutter: u32,
) -> (Vec<u32>, Vec<u32>, Vec<Texel>) {
    let texels = (size[0] * size[1]) as usize;
    let verts = gpu
        .buffer_from(
            "verts",
            &texture_bake::pack_vertices(&m.positions, &m.normals, &m.uvs),
        )
        .unwrap();
    let indices = gpu.buffer_from("indices", &m.indices).unwrap();
    let ids = gpu.buffer("ids", texels as u64 * 4 + 16).unwrap();
    let a = gpu.buffer("seeds a", texels as u64 * 4 + 16).unwrap();
    let b = gpu.buffer("seeds b", texels as u64 * 4 + 16).unwrap();
    let out = gpu
        .buffer("texels", texels as u64 * texture_bake::TEXEL_BYTES)
        .unwrap();
    let mut rec = gpu.record("texture_bake test");
    rec.fill(&ids, NONE);
    let n_tris = (m.indices.len() / 3) as u32;
    texture_bake::record_cover(&mut rec, size, &verts, &indices, &ids, 0, n_tris).unwrap();
    let seeds = jump_flood::record_flood(&mut rec, size, gutter, &ids, &a, &b).unwrap();
    texture_bake::record_resolve(
        &mut rec,
        size,
        gutter,
        &verts,
        &indices,
        &ids,
        seeds,
        &out,
        0,
        texels as u32,
    )
    .unwrap();
    rec.submit().unwrap();
    let ids_v: Vec<u32> = ids.read(0, texels).unwrap();
    let seeds_v: Vec<u32> = seeds.read(0, texels).unwrap();
    let words: Vec<[f32; 4]> = out.read(0, texels * 3).unwrap();
    let t = words.chunks(3).map(Texel::from_words).collect();
    (ids_v, seeds_v, t)
}

/// Coverage equals the CPU reference's exactly, except texels whose centre is within 1e-5 texels of an
/// edge; every texel is covered by at most one triangle (the top-left rule on shared edges, counted over
/// all triangles on the CPU), and every texel inside the grid's cells that were kept by exactly one;
/// barycentrics, points and normals of texels with the same triangle within 1e-5 absolute; gutter texels
/// (within 8 texels of a covered one) have the jump flood's triangle and barycentrics on the triangle.
#[test]
fn texture_bake_matches_cpu_reference_on_odd_sizes() {
    with_gpu(|gpu| {
        for (size, cells, seed) in [
            ([37u32, 53u32], [7usize, 9usize], 1u64),
            ([1, 1], [1, 1], 2),
            ([65, 63], [13, 11], 3),
            ([13, 7], [3, 2], 4),
        ] {
            let m = uv_mesh(size, cells, seed);
            let gutter = 8;
            let texels = (size[0] * size[1]) as usize;
            let ids = cpu_bake::cover(&m.uvs, &m.indices, size);
            // Coverage count over all triangles: at most one per texel.
            let mut count = vec![0u32; texels];
            for t in 0..m.indices.len() / 3 {
                let r = cpu_bake::load_tri(&m.uvs, &m.indices, size, t);
                for (k, c) in count.iter_mut().enumerate() {
                    let p = [
                        (k as u32 % size[0]) as f32 + 0.5,
                        (k as u32 / size[0]) as f32 + 0.5,
                    ];
                    if r.area > 0.0 && cpu_bake::covers(&r, cpu_bake::weights(&r, p)) {
                        *c += 1;
                    }
                }
            }
            assert!(
                count.iter().all(|&c| c <= 1),
                "size {size:?}: a texel is covered by two triangles"
            );
            let covered = ids.iter().filter(|&&t| t != NONE).count();
            assert_eq!(covered, count.iter().filter(|&&c| c == 1).count());
            let (g_ids, g_seeds, g_tex) = gpu_cover_and_resolve(gpu, &m, size, gutter);
            let mut near_edge_diffs = 0;
            for k in 0..texels {
                if g_ids[k] != ids[k] {
                    let d = edge_distance(&m, size, k);
                    assert!(
                        d < 1e-5,
                        "size {size:?} texel {k}: GPU triangle {} CPU {} at {d} texels from an edge",
                        g_ids[k],
                        ids[k]
                    );
                    near_edge_diffs += 1;
                }
            }
            let seeds = cpu_jfa::flood(&g_ids, size, gutter);
            assert_eq!(g_seeds, seeds, "size {size:?}: jump flood seeds differ");
            let tex = cpu_bake::resolve(
                &m.positions,
                &m.normals,
                &m.uvs,
                &m.indices,
                &g_ids,
                &seeds,
                size,
                gutter,
                0,
                texels,
            );
            let mut worst = 0f32;
            let mut kinds = [0usize; 3];
            for k in 0..texels {
                let (a, b) = (&g_tex[k], &tex[k]);
                assert_eq!((a.tri, a.kind), (b.tri, b.kind), "size {size:?} texel {k}");
                kinds[a.kind as usize] += 1;
                if a.kind == 0 {
                    continue;
                }
                for (x, y) in a
                    .bary
                    .iter()
                    .chain(&a.point)
                    .chain(&a.normal)
                    .zip(b.bary.iter().chain(&b.point).chain(&b.normal))
                {
                    assert!(x.is_finite());
                    worst = worst.max((x - y).abs());
                }
                assert!(
                    a.bary.iter().all(|&v| v >= -1e-6),
                    "texel {k}: barycentrics {:?}",
                    a.bary
                );
            }
            assert!(worst <= 1e-5, "size {size:?}: resolve differs by {worst}");
            assert_eq!(kinds[1], covered);
            eprintln!(
                "texture_bake {size:?}: {} triangles, {covered} covered, {} gutter, {} empty texels, \
                 {near_edge_diffs} coverage differences within 1e-5 of an edge, resolve max diff {worst:.2e}",
                m.indices.len() / 3,
                kinds[2],
                kinds[0]
            );
            if size[0] > 16 {
                assert!(
                    covered > texels / 4 && kinds[2] > 0,
                    "size {size:?}: test mesh too sparse"
                );
            }
        }
    });
}

/// The jump flood of random sparse seeds equals the CPU reference exactly, and within the reach (8 texels)
/// finds the nearest seed's distance for at least 99% of texels (brute force), and for every texel a seed
/// at most 1 texel farther than the nearest (jump flooding is approximate).
#[test]
fn jump_flood_matches_cpu_reference_and_finds_nearest_seeds() {
    with_gpu(|gpu| {
        for (size, density, seed) in [
            ([1u32, 1u32], 2u64, 5u64),
            ([37, 53], 40, 6),
            ([129, 31], 200, 7),
        ] {
            let mut rng = Rng(seed);
            let texels = (size[0] * size[1]) as usize;
            let src: Vec<u32> = (0..texels)
                .map(|_| {
                    if rng.next_u64() % density == 0 {
                        1
                    } else {
                        NONE
                    }
                })
                .collect();
            let reach = 8;
            let cpu = cpu_jfa::flood(&src, size, reach);
            let s = gpu.buffer_from("src", &src).unwrap();
            let a = gpu.buffer("a", texels as u64 * 4).unwrap();
            let b = gpu.buffer("b", texels as u64 * 4).unwrap();
            let mut rec = gpu.record("jump_flood test");
            let res = jump_flood::record_flood(&mut rec, size, reach, &s, &a, &b).unwrap();
            rec.submit().unwrap();
            let got: Vec<u32> = res.read(0, texels).unwrap();
            assert_eq!(got, cpu, "size {size:?}");
            let d2 = |t: usize, s: usize| {
                let w = size[0] as i64;
                let (dx, dy) = (t as i64 % w - s as i64 % w, t as i64 / w - s as i64 / w);
                dx * dx + dy * dy
            };
            let seeds: Vec<usize> = (0..texels).filter(|&t| src[t] != NONE).collect();
            let (mut within, mut exact) = (0usize, 0usize);
            for t in 0..texels {
                let best = seeds.iter().map(|&s| d2(t, s)).min();
                if let Some(best) = best.filter(|&b| b <= (reach * reach) as i64) {
                    within += 1;
                    assert!(got[t] != NONE, "size {size:?} texel {t}: no seed found");
                    let found = d2(t, got[t] as usize);
                    if found == best {
                        exact += 1;
                    }
                    assert!(
                        (found as f64).sqrt() <= (best as f64).sqrt() + 1.0,
                        "size {size:?} texel {t}: seed at {found} (squared), nearest at {best}"
                    );
                }
            }
            eprintln!(
                "jump_flood {size:?}: {exact} of {within} texels within reach got the nearest seed"
            );
            assert!(
                exact as f64 >= 0.999 * within as f64,
                "size {size:?}: {exact} of {within}"
            );
        }
    });
}

/// Push-pull of random sparse images equals the CPU reference bit for bit and leaves no empty texel;
/// filled texels keep their value.
#[test]
fn push_pull_matches_cpu_reference_and_fills_every_texel() {
    with_gpu(|gpu| {
        for (size, density, seed) in [
            ([1u32, 1u32], 1u64, 8u64),
            ([37, 53], 30, 9),
            ([127, 5], 50, 10),
            ([64, 65], 500, 11),
        ] {
            let mut rng = Rng(seed);
            let texels = (size[0] * size[1]) as usize;
            let img: Vec<u32> = (0..texels)
                .map(|_| {
                    if rng.next_u64() % density == 0 {
                        (rng.next_u64() as u32 & 0x00ff_ffff) | 0xff00_0000
                    } else {
                        0
                    }
                })
                .collect();
            let cpu = cpu_pp::fill(&img, size);
            let levels = gpu
                .buffer("levels", push_pull::pyramid_texels(size) * 4)
                .unwrap();
            levels.write(0, &img).unwrap();
            let mut rec = gpu.record("push_pull test");
            push_pull::record_fill(&mut rec, size, &levels).unwrap();
            rec.submit().unwrap();
            let got: Vec<u32> = levels.read(0, texels).unwrap();
            assert_eq!(got, cpu, "size {size:?}");
            if img.iter().any(|&c| c >> 24 != 0) {
                assert!(
                    got.iter().all(|&c| c >> 24 == 255),
                    "size {size:?}: an empty texel is left"
                );
            }
            for k in 0..texels {
                if img[k] >> 24 != 0 {
                    assert_eq!(got[k], img[k]);
                }
            }
        }
    });
}
