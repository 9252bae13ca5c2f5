//! GLB (binary glTF 2.0) writer: one node and one mesh per layer, named after the layer, with POSITION,
//! NORMAL, COLOR_0 (unsigned-byte normalised RGBA) and u32 indices. Meshes are expected in the output frame
//! (+Y up, facing +Z, counter-clockwise front faces), which is glTF's own.

use crate::io::write_atomic;
use crate::{Error, Result};
use serde_json::json;
use std::path::Path;

/// One named mesh to write.
pub struct GlbMesh<'a> {
    /// Node and mesh name.
    pub name: &'a str,
    /// Positions.
    pub positions: &'a [[f32; 3]],
    /// Unit normals (zero vectors are replaced by +Y so the file stays valid).
    pub normals: &'a [[f32; 3]],
    /// RGBA colours in [0, 1].
    pub colors: &'a [[f32; 4]],
    /// Triangle indices.
    pub indices: &'a [u32],
}

fn pad4(buf: &mut Vec<u8>, byte: u8) {
    while buf.len() % 4 != 0 {
        buf.push(byte);
    }
}

/// Encodes `meshes` as a GLB byte vector. Meshes without triangles are left out (glTF has no empty
/// primitives).
pub fn encode(meshes: &[GlbMesh<'_>]) -> Result<Vec<u8>> {
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut gl_meshes = Vec::new();
    let mut nodes = Vec::new();
    for m in meshes {
        let n = m.positions.len();
        if m.normals.len() != n || m.colors.len() != n {
            return Err(Error::internal(format!(
                "mesh '{}': {} positions, {} normals, {} colours",
                m.name,
                n,
                m.normals.len(),
                m.colors.len()
            )));
        }
        if m.indices.is_empty() || n == 0 {
            continue;
        }
        if let Some(&bad) = m.indices.iter().find(|&&i| i as usize >= n) {
            return Err(Error::internal(format!(
                "mesh '{}': index {bad} >= {n} vertices",
                m.name
            )));
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in m.positions {
            for a in 0..3 {
                if !p[a].is_finite() {
                    return Err(Error::internal(format!(
                        "mesh '{}': non-finite position {p:?}",
                        m.name
                    )));
                }
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let mut add_view = |bytes: &[u8], target: u32, stride: Option<u32>| {
            pad4(&mut bin, 0);
            let offset = bin.len();
            bin.extend_from_slice(bytes);
            let mut v = json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": target});
            if let Some(s) = stride {
                v["byteStride"] = json!(s);
            }
            views.push(v);
            views.len() - 1
        };
        let pos_view = add_view(bytemuck::cast_slice(m.positions), 34962, Some(12));
        let normals: Vec<[f32; 3]> = m
            .normals
            .iter()
            .map(|v| {
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if l.is_finite() && l > 1e-12 {
                    [v[0] / l, v[1] / l, v[2] / l]
                } else {
                    [0.0, 1.0, 0.0]
                }
            })
            .collect();
        let nrm_view = add_view(bytemuck::cast_slice(&normals), 34962, Some(12));
        let colors: Vec<[u8; 4]> = m
            .colors
            .iter()
            .map(|c| c.map(|x| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
            .collect();
        let col_view = add_view(bytemuck::cast_slice(&colors), 34962, Some(4));
        let idx_view = add_view(bytemuck::cast_slice(m.indices), 34963, None);
        let a0 = accessors.len();
        accessors.push(json!({"bufferView": pos_view, "componentType": 5126, "count": n, "type": "VEC3", "min": lo, "max": hi}));
        accessors.push(
            json!({"bufferView": nrm_view, "componentType": 5126, "count": n, "type": "VEC3"}),
        );
        accessors.push(json!({"bufferView": col_view, "componentType": 5121, "normalized": true, "count": n, "type": "VEC4"}));
        accessors.push(json!({"bufferView": idx_view, "componentType": 5125, "count": m.indices.len(), "type": "SCALAR"}));
        gl_meshes.push(json!({
            "name": m.name,
            "primitives": [{
                "attributes": {"POSITION": a0, "NORMAL": a0 + 1, "COLOR_0": a0 + 2},
                "indices": a0 + 3,
                "mode": 4
            }]
        }));
        nodes.push(json!({"name": m.name, "mesh": gl_meshes.len() - 1}));
    }
    pad4(&mut bin, 0);
    let node_ids: Vec<usize> = (0..nodes.len()).collect();
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": concat!("stdgen ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"name": "character", "nodes": node_ids}],
        "nodes": nodes,
    });
    if !gl_meshes.is_empty() {
        doc["meshes"] = json!(gl_meshes);
        doc["accessors"] = json!(accessors);
        doc["bufferViews"] = json!(views);
        doc["buffers"] = json!([{"byteLength": bin.len()}]);
    }
    let mut text =
        serde_json::to_vec(&doc).map_err(|e| Error::internal(format!("glTF JSON: {e}")))?;
    pad4(&mut text, b' ');
    let total = 12 + 8 + text.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
    let total32 = u32::try_from(total)
        .map_err(|_| Error::OverBudget(format!("GLB of {total} bytes exceeds 4 GiB")))?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total32.to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    if !bin.is_empty() {
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
    }
    Ok(out)
}

/// Writes `meshes` to `path` atomically (a temporary file renamed into place), so a failure never leaves
/// a partial file behind.
pub fn write(path: &Path, meshes: &[GlbMesh<'_>]) -> Result<()> {
    let bytes = encode(meshes)?;
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glb_header_and_chunks_are_consistent() {
        let m = GlbMesh {
            name: "body",
            positions: &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            normals: &[[0.0, 0.0, 1.0]; 3],
            colors: &[[1.0, 0.5, 0.0, 1.0]; 3],
            indices: &[0, 1, 2],
        };
        let b = encode(&[m]).unwrap();
        assert_eq!(&b[0..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
            b.len()
        );
        let jlen = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
        let doc: serde_json::Value = serde_json::from_slice(&b[20..20 + jlen]).unwrap();
        assert_eq!(doc["nodes"][0]["name"], "body");
        assert_eq!(doc["accessors"][0]["max"][0], 1.0);
        let blen = u32::from_le_bytes(b[20 + jlen..24 + jlen].try_into().unwrap()) as usize;
        assert_eq!(
            blen,
            doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize
        );
    }

    #[test]
    fn out_of_range_index_is_an_error() {
        let m = GlbMesh {
            name: "x",
            positions: &[[0.0; 3]],
            normals: &[[0.0; 3]],
            colors: &[[0.0; 4]],
            indices: &[0, 0, 5],
        };
        assert!(encode(&[m]).is_err());
    }
}
