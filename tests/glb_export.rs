//! The GLB of a generated character read back with the gltf crate's importer: one named node and mesh per
//! non-empty layer, in the requested order, with every attribute equal to the character's buffers.

mod support;

use stdgen::field::Layer;
use stdgen::pipeline::{self, GenerateOptions};
use support::gpu::with_gpu;

#[test]
fn glb_of_the_reference_character_reads_back_exactly() {
    with_gpu(|gpu| {
        let opts = GenerateOptions {
            grid: [48, 48, 72],
            layers: vec![Layer::Hair, Layer::Body, Layer::Cloth],
            ..Default::default()
        };
        let c = pipeline::generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        assert_eq!(c.layers.len(), 3);
        let bytes = stdgen::export::to_glb(&c).unwrap();
        let (doc, buffers, images) =
            gltf::import_slice(&bytes).expect("the gltf importer accepts it");
        assert!(images.is_empty());
        assert_eq!(buffers.len(), 1);
        let scene = doc.default_scene().expect("a default scene");
        let nodes: Vec<_> = scene.nodes().collect();
        assert_eq!(nodes.len(), 3, "one node per layer");
        for (node, layer) in nodes.iter().zip(&c.layers) {
            assert!(!layer.mesh.indices.is_empty(), "{:?} is empty", layer.layer);
            assert_eq!(node.name(), Some(layer.layer.name()));
            let mesh = node.mesh().expect("a mesh per node");
            assert_eq!(mesh.name(), Some(layer.layer.name()));
            let prims: Vec<_> = mesh.primitives().collect();
            assert_eq!(prims.len(), 1);
            let r = prims[0].reader(|b| Some(&buffers[b.index()]));
            let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
            assert_eq!(
                pos,
                layer.mesh.positions,
                "{} positions",
                layer.layer.name()
            );
            let nrm: Vec<[f32; 3]> = r.read_normals().unwrap().collect();
            assert_eq!(nrm.len(), pos.len());
            for (got, want) in nrm.iter().zip(&layer.mesh.normals) {
                let l = (got[0] * got[0] + got[1] * got[1] + got[2] * got[2]).sqrt();
                assert!((l - 1.0).abs() < 1e-5, "unit normal, length {l}");
                let d = got[0] * want[0] + got[1] * want[1] + got[2] * want[2];
                let wl = (want[0] * want[0] + want[1] * want[1] + want[2] * want[2]).sqrt();
                assert!(
                    wl < 1e-12 || (d / wl - 1.0).abs() < 1e-5,
                    "normal direction kept"
                );
            }
            let col: Vec<[u8; 4]> = r.read_colors(0).unwrap().into_rgba_u8().collect();
            let want_col: Vec<[u8; 4]> = layer
                .mesh
                .colors
                .iter()
                .map(|c| c.map(|x| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
                .collect();
            assert_eq!(col, want_col, "{} colours", layer.layer.name());
            let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
            assert_eq!(idx, layer.mesh.indices, "{} indices", layer.layer.name());
            let bb = prims[0].bounding_box();
            assert_eq!(
                (bb.min, bb.max),
                layer.bounds,
                "{} bounds",
                layer.layer.name()
            );
        }
    });
}
