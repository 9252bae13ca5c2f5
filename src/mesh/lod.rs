//! Levels of detail: for a layer's mesh (LOD0), coarser index buffers over LOD0's own vertex buffer, so
//! the UVs, tangents and baked textures of LOD0 stay valid for every level.
//!
//! Each level is simplified from LOD0 with meshoptimizer (quadric edge collapse that keeps surviving
//! vertices where they were), with open borders locked as [`super::simplify`] locks them, so layers that
//! meet along a border still meet at every level. A UV atlas splits vertices at seams (see
//! [`Mesh::weld`]); meshoptimizer pairs split vertices by position and collapses a seam only along itself,
//! both sides alike ([`LodSeams::Slide`], the default), or every seam vertex can be locked
//! ([`LodSeams::Lock`]). Either way a collapse maps a render vertex to a render vertex of its own chart,
//! so no triangle of a level spans two charts. Each level's triangles are ordered for the post-transform
//! vertex cache.

use super::Mesh;
use crate::{Error, Result};

/// How UV seams are treated when simplifying a level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LodSeams {
    /// Seam vertices collapse along their seam only, both sides of the seam alike (meshoptimizer's seam
    /// handling): the measured choice (BENCHMARKS.md "LOD levels": lower Chamfer at the same triangle
    /// count than locking, because long seams otherwise keep every vertex).
    #[default]
    Slide,
    /// Every vertex on a UV seam (a welded vertex split into several render vertices) stays.
    Lock,
}

/// The default extra levels when some are asked for by count: halving the triangles each time.
pub fn halving_ratios(count: usize) -> Vec<f32> {
    (1..=count).map(|k| 0.5f32.powi(k as i32)).collect()
}

/// The most extra levels a layer may have.
pub const MAX_LODS: usize = 8;

/// Checks extra-level ratios (fractions of LOD0's triangles): each in (0, 1), strictly decreasing, at
/// most [`MAX_LODS`]; errors name the offending value.
pub fn validate_ratios(ratios: &[f32]) -> Result<()> {
    if ratios.len() > MAX_LODS {
        return Err(Error::invalid(format!(
            "{} LOD levels asked for; at most {MAX_LODS}",
            ratios.len()
        )));
    }
    for (i, &r) in ratios.iter().enumerate() {
        if !(r.is_finite() && r > 0.0 && r < 1.0) {
            return Err(Error::invalid(format!(
                "LOD {} ratio {r} is not in (0, 1) (a fraction of LOD0's triangles)",
                i + 1
            )));
        }
        if i > 0 && r >= ratios[i - 1] {
            return Err(Error::invalid(format!(
                "LOD {} ratio {r} is not below LOD {}'s {} (ratios must decrease)",
                i + 1,
                i,
                ratios[i - 1]
            )));
        }
    }
    Ok(())
}

/// Parses extra levels: a count `N` (ratios 1/2, 1/4, ... 1/2^N; `0` for none) or a list of ratios
/// (`0.5,0.25`); errors name the offending text.
pub fn parse_lods(s: &str) -> Result<Vec<f32>> {
    let s = s.trim();
    if !s.contains(['.', ',']) {
        let n = s.parse::<usize>().map_err(|_| {
            Error::invalid(format!(
                "LOD levels '{s}': give a count (e.g. 3) or decreasing ratios (e.g. 0.5,0.25)"
            ))
        })?;
        if n > MAX_LODS {
            return Err(Error::invalid(format!(
                "LOD levels '{s}': at most {MAX_LODS}"
            )));
        }
        return Ok(halving_ratios(n));
    }
    let mut out = Vec::new();
    for part in s.split(',') {
        let r = part
            .trim()
            .parse::<f32>()
            .map_err(|_| Error::invalid(format!("LOD levels '{s}': '{part}' is not a number")))?;
        out.push(r);
    }
    validate_ratios(&out)?;
    Ok(out)
}

/// The largest error a level may have, relative to LOD0's extent (meshoptimizer's `target_error`): a level
/// stops above its triangle target rather than exceed it. Measured at the default grid and game budgets:
/// without a cap the cloth's 1/8 level (1,619 charts) reached an error of 0.19 m (9 % of the extent).
pub const MAX_RELATIVE_ERROR: f32 = 0.01;

/// The viewport height, in pixels, the screen coverages are computed for.
pub const COVERAGE_VIEWPORT_PX: f32 = 1080.0;

/// One extra level of a layer: an index buffer over LOD0's vertices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LodLevel {
    /// The fraction of LOD0's triangles asked for.
    pub ratio: f32,
    /// Triangle vertex indices into LOD0's vertex buffer, three per triangle, counter-clockwise.
    pub indices: Vec<u32>,
    /// meshoptimizer's error estimate of this level against LOD0, in output units (a distance).
    pub error: f32,
    /// Below this screen coverage (the layer's largest extent as a fraction of a 1080-pixel viewport's
    /// height) this level's error is under one pixel: an engine may switch to it there. In (0, 1];
    /// decreasing from level to level.
    pub screen_coverage: f32,
    /// Seconds spent making this level.
    pub time_s: f64,
}

impl LodLevel {
    /// Number of triangles.
    pub fn n_triangles(&self) -> usize {
        self.indices.len() / 3
    }
}

/// Vertices on a UV seam: welded vertices with more than one render vertex (none without an atlas).
pub fn seam_vertices(mesh: &Mesh) -> Vec<bool> {
    let n = mesh.positions.len();
    if mesh.weld.len() != n {
        return vec![false; n];
    }
    let m = mesh.weld.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
    let mut count = vec![0u32; m];
    for &w in &mesh.weld {
        count[w as usize] += 1;
    }
    mesh.weld.iter().map(|&w| count[w as usize] > 1).collect()
}

/// Makes the extra levels of `mesh` (LOD0) for `ratios` (see [`validate_ratios`]). A level never has
/// more triangles than the one before it; meshoptimizer may stop above a level's target where the
/// topology (locked borders, seams) allows no further collapse or the next would exceed
/// [`MAX_RELATIVE_ERROR`].
pub fn build_lods(mesh: &Mesh, ratios: &[f32], seams: LodSeams) -> Result<Vec<LodLevel>> {
    validate_ratios(ratios)?;
    let n = mesh.positions.len();
    if let Some(&bad) = mesh.indices.iter().find(|&&i| i as usize >= n) {
        return Err(Error::internal(format!(
            "LOD: index {bad} out of range for {n} vertices"
        )));
    }
    let tris = mesh.n_triangles();
    if ratios.is_empty() || tris == 0 {
        return Ok(ratios
            .iter()
            .map(|&ratio| LodLevel {
                ratio,
                screen_coverage: 1.0,
                ..Default::default()
            })
            .collect());
    }
    let adapter = meshopt::VertexDataAdapter::new(bytemuck::cast_slice(&mesh.positions), 12, 0)
        .map_err(|e| Error::internal(format!("LOD: vertex adapter: {e}")))?;
    let scale = meshopt::simplify_scale(&adapter);
    let (lo, hi) = mesh.bounds();
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let lock = match seams {
        LodSeams::Lock => Some(seam_vertices(mesh)),
        LodSeams::Slide => None,
    };
    let mut out: Vec<LodLevel> = Vec::with_capacity(ratios.len());
    for &ratio in ratios {
        let t0 = std::time::Instant::now();
        let target = ((tris as f64 * ratio as f64).round() as usize).max(1);
        let mut rel = 0.0f32;
        let simplified = match &lock {
            Some(l) => meshopt::simplify_with_locks(
                &mesh.indices,
                &adapter,
                l,
                target * 3,
                MAX_RELATIVE_ERROR,
                meshopt::SimplifyOptions::LockBorder,
                Some(&mut rel),
            ),
            None => meshopt::simplify(
                &mesh.indices,
                &adapter,
                target * 3,
                MAX_RELATIVE_ERROR,
                meshopt::SimplifyOptions::LockBorder,
                Some(&mut rel),
            ),
        };
        let mut error = rel * scale;
        // A level never has more triangles (or less error) than the one before it.
        let indices = match out.last() {
            Some(prev) if simplified.len() >= prev.indices.len() => {
                error = error.max(prev.error);
                prev.indices.clone()
            }
            _ => meshopt::optimize_vertex_cache(&simplified, n),
        };
        let mut coverage = if error > 0.0 && extent > 0.0 {
            (extent / (error * COVERAGE_VIEWPORT_PX)).min(1.0)
        } else {
            1.0
        };
        if let Some(prev) = out.last() {
            // Strictly decreasing, as glTF's MSFT_lod screen coverages must be.
            coverage = coverage.min(prev.screen_coverage * 0.999);
        }
        out.push(LodLevel {
            ratio,
            indices,
            error,
            screen_coverage: coverage,
            time_s: t0.elapsed().as_secs_f64(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios_are_validated_with_named_values() {
        assert!(validate_ratios(&[0.5, 0.25]).is_ok());
        assert!(validate_ratios(&[]).is_ok());
        let e = validate_ratios(&[0.5, 0.5])
            .unwrap_err()
            .message()
            .to_string();
        assert!(e.contains("LOD 2 ratio 0.5"), "{e}");
        let e = validate_ratios(&[1.0]).unwrap_err().message().to_string();
        assert!(e.contains("LOD 1 ratio 1"), "{e}");
        let e = validate_ratios(&[f32::NAN])
            .unwrap_err()
            .message()
            .to_string();
        assert!(e.contains("NaN"), "{e}");
        assert!(validate_ratios(&[0.0]).is_err());
        assert!(validate_ratios(&halving_ratios(MAX_LODS + 1)).is_err());
    }

    #[test]
    fn lods_parse_as_count_or_ratios() {
        assert_eq!(parse_lods("0").unwrap(), Vec::<f32>::new());
        assert_eq!(parse_lods("3").unwrap(), vec![0.5, 0.25, 0.125]);
        assert_eq!(parse_lods("0.6, 0.2").unwrap(), vec![0.6, 0.2]);
        let e = parse_lods("0.5,x").unwrap_err().message().to_string();
        assert!(e.contains("'x'"), "{e}");
        let e = parse_lods("0.2,0.4").unwrap_err().message().to_string();
        assert!(e.contains("0.4"), "{e}");
        assert!(parse_lods("many").unwrap_err().message().contains("many"));
        assert!(parse_lods("99").is_err());
    }

    #[test]
    fn seam_vertices_follow_the_weld_map() {
        let m = Mesh {
            positions: vec![[0.0; 3]; 4],
            weld: vec![0, 1, 0, 2],
            ..Default::default()
        };
        assert_eq!(seam_vertices(&m), vec![true, false, true, false]);
        let plain = Mesh {
            positions: vec![[0.0; 3]; 2],
            ..Default::default()
        };
        assert_eq!(seam_vertices(&plain), vec![false, false]);
    }
}
