//! Helpers of the diffusion tests: working copies of the tiny golden pipeline folders, the multi-view
//! pipeline's prompt embeddings file, and the tiny S-LRM converted from its checkpoint.

use super::{golden_path, Golden};
use std::path::{Path, PathBuf};

/// Copies the folder `src` to `dst`, leaving out every file whose path relative to `src` fails `keep`.
pub fn copy_tree(src: &Path, dst: &Path, keep: &dyn Fn(&Path) -> bool) {
    fn walk(src: &Path, dst: &Path, rel: &Path, keep: &dyn Fn(&Path) -> bool) {
        std::fs::create_dir_all(dst).unwrap();
        for e in std::fs::read_dir(src).unwrap() {
            let e = e.unwrap();
            let r = rel.join(e.file_name());
            if e.file_type().unwrap().is_dir() {
                walk(&e.path(), &dst.join(e.file_name()), &r, keep);
            } else if keep(&r) {
                std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
            }
        }
    }
    walk(src, dst, Path::new(""), keep);
}

/// Writes float32 tensors `(name, shape, values)` as a safetensors file.
pub fn write_safetensors(path: &Path, tensors: &[(&str, Vec<usize>, Vec<f32>)]) {
    use safetensors::tensor::{Dtype, TensorView};
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.to_string(),
                TensorView::new(Dtype::F32, s.clone(), bytemuck::cast_slice(d)).unwrap(),
            )
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

/// Writes `dir/prompt_embeds.safetensors` from the golden case's prompt stand-ins, split into the normal
/// and colour branches.
pub fn write_prompt_embeds(dir: &Path) {
    let p = Golden::open("mv_tiny/case.safetensors").f32("pipe_prompt_embeds");
    let (n, c) = p.split_at(p.len() / 2);
    write_safetensors(
        &dir.join("prompt_embeds.safetensors"),
        &[
            ("normal_embeds", vec![6, 77, 24], n.to_vec()),
            ("clr_embeds", vec![6, 77, 24], c.to_vec()),
        ],
    );
}

/// `dir/mv`: mv_tiny (safetensors only) plus its prompt embeddings file.
pub fn multiview_model(dir: &Path) -> PathBuf {
    let m = dir.join("mv");
    copy_tree(Path::new(&golden_path("mv_tiny")), &m, &|p| {
        p.extension().is_none_or(|e| e != "bin")
    });
    write_prompt_embeds(&m);
    m
}

/// The tiny S-LRM converted from its golden checkpoint to `path`.
pub fn tiny_slrm(path: &Path) {
    let cfg = stdgen::nn::config::ModelConfig::from_config_file(
        golden_path("slrm_tiny/config.json").as_ref(),
    )
    .unwrap();
    stdgen::nn::convert::convert(
        golden_path("slrm_tiny/weights.pth").as_ref(),
        path,
        &stdgen::nn::convert::ConvertOptions {
            config: Some(cfg),
            ..Default::default()
        },
    )
    .unwrap();
}
