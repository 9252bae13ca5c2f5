//! Files for engines: GLB with one named node and mesh per layer (and its material, with baked textures;
//! the body's mesh also has the face's iris and brow/lash primitives).

pub mod glb;

use crate::field::{ColourSpace, Layer};
use crate::pipeline::Character;
use crate::Result;
use glb::{GlbMesh, GlbOverlay, OverlayAlpha};
use std::borrow::Cow;
use std::path::Path;

/// The face's primitives on the body layer: the iris (alpha-tested, `KHR_texture_transform` for the
/// gaze) and the brow/lash overlay (blended).
fn overlays(c: &Character) -> Vec<GlbOverlay<'_>> {
    let Some(f) = &c.face else { return Vec::new() };
    // The body's base colour has the face's base skin (no iris, brows or lashes): without it the
    // primitives would have nothing to sit on.
    if c.layer(Layer::Body).is_none_or(|l| l.textures.is_none()) {
        return Vec::new();
    }
    let mut out = Vec::new();
    for (p, name, alpha, transform) in [
        (&f.iris, "iris", OverlayAlpha::Mask(0.5), true),
        (&f.brow_lash, "brow_lash", OverlayAlpha::Blend, false),
    ] {
        if let Some(p) = p {
            out.push(GlbOverlay {
                name,
                positions: &p.mesh.positions,
                normals: &p.mesh.normals,
                uvs: &p.mesh.uvs,
                indices: &p.mesh.indices,
                image: &p.image,
                alpha,
                texture_transform: transform,
            });
        }
    }
    out
}

/// Each layer's vertex colours as linear RGBA (glTF's `COLOR_0` is linear).
fn linear_colours(c: &Character) -> Vec<Cow<'_, [[f32; 4]]>> {
    let space = c.colour_space;
    c.layers
        .iter()
        .map(|l| match space {
            ColourSpace::Linear => Cow::Borrowed(&l.mesh.colors[..]),
            _ => Cow::Owned(
                l.mesh
                    .colors
                    .iter()
                    .map(|c| {
                        [
                            space.to_linear(c[0]),
                            space.to_linear(c[1]),
                            space.to_linear(c[2]),
                            c[3],
                        ]
                    })
                    .collect(),
            ),
        })
        .collect()
}

/// Each layer's coarser levels, for `MSFT_lod`.
fn lods(c: &Character) -> Vec<Vec<glb::GlbLod<'_>>> {
    c.layers
        .iter()
        .map(|l| {
            l.lods
                .iter()
                .map(|d| glb::GlbLod {
                    indices: &d.indices,
                    screen_coverage: d.screen_coverage,
                })
                .collect()
        })
        .collect()
}

fn meshes<'c>(
    c: &'c Character,
    colours: &'c [Cow<'c, [[f32; 4]]>],
    overlays: &'c [GlbOverlay<'c>],
    lods: &'c [Vec<glb::GlbLod<'c>>],
) -> Vec<GlbMesh<'c>> {
    c.layers
        .iter()
        .zip(colours)
        .zip(lods)
        .map(|((l, colours), lods)| GlbMesh {
            name: l.layer.name(),
            positions: &l.mesh.positions,
            normals: &l.mesh.normals,
            colors: colours,
            uvs: &l.mesh.uvs,
            indices: &l.mesh.indices,
            textures: l.textures.as_ref().map(|t| glb::GlbTextures {
                base_color: &t.base_color,
                normal: &t.normal,
                tangents: &t.tangents,
            }),
            overlays: if l.layer == Layer::Body {
                overlays
            } else {
                &[]
            },
            lods,
        })
        .collect()
}

/// Encodes `c` as GLB (one node/mesh per non-empty layer).
pub fn to_glb(c: &Character) -> Result<Vec<u8>> {
    let (o, k, d) = (overlays(c), linear_colours(c), lods(c));
    glb::encode(&meshes(c, &k, &o, &d))
}

/// Writes `c` as GLB to `path` (atomically: no partial file on failure).
pub fn save_glb(c: &Character, path: &Path) -> Result<()> {
    let (o, k, d) = (overlays(c), linear_colours(c), lods(c));
    glb::write(path, &meshes(c, &k, &o, &d))
}
