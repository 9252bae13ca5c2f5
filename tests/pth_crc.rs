//! The `.pth` (torch.save zip) reader verifies each record's CRC-32: a flipped byte inside a tensor's
//! storage record of a real checkpoint (`golden/mv_tiny/image_encoder/pytorch_model.bin`) is a named error
//! when that tensor is read, not silently different weights; the untouched file reads and matches the
//! safetensors copy of the same weights exactly.

mod support;

use std::io::Read;
use stdgen::nn::pth::PthCheckpoint;
use stdgen::nn::weights::TensorFile;
use support::golden_path;

fn bin() -> std::path::PathBuf {
    golden_path("mv_tiny/image_encoder/pytorch_model.bin").into()
}

#[test]
fn pth_reader_reads_the_untouched_checkpoint_exactly() {
    let ck = PthCheckpoint::open(&bin()).unwrap();
    let st = TensorFile::open(&std::path::PathBuf::from(golden_path(
        "mv_tiny/image_encoder/model.safetensors",
    )))
    .unwrap();
    assert!(!ck.tensors().is_empty());
    for t in ck.tensors() {
        let a = ck.read_f32(t).unwrap();
        let b = st.f32(&t.name).unwrap();
        assert_eq!(a, &b[..], "{}", t.name);
    }
}

#[test]
fn pth_reader_refuses_a_flipped_byte_by_crc() {
    let bytes = std::fs::read(bin()).unwrap();
    // The storage record of the largest tensor, and where its bytes start in the file.
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes.clone())).unwrap();
    let (name, start, size) = (0..zip.len())
        .map(|i| {
            let f = zip.by_index(i).unwrap();
            (f.name().to_string(), f.data_start(), f.compressed_size())
        })
        .filter(|(n, _, _)| n.contains("/data/"))
        .max_by_key(|x| x.2)
        .unwrap();
    {
        let mut f = zip.by_name(&name).unwrap();
        assert_eq!(f.compression(), zip::CompressionMethod::Stored, "{name}");
        let mut v = Vec::new();
        f.read_to_end(&mut v).unwrap();
    }
    let mut bad = bytes;
    let at = (start + size / 2) as usize;
    bad[at] ^= 0x10;
    let path = std::env::temp_dir().join(format!("stdgen-pth-crc-{}.bin", std::process::id()));
    std::fs::write(&path, &bad).unwrap();
    let ck = PthCheckpoint::open(&path).unwrap();
    let key = name.rsplit('/').next().unwrap().to_string();
    let mut errors = Vec::new();
    for t in ck.tensors().iter().filter(|t| t.storage == key) {
        match ck.read_f32(t) {
            Ok(_) => {}
            Err(e) => errors.push(e.to_string()),
        }
    }
    let _ = std::fs::remove_file(&path);
    assert!(
        !errors.is_empty(),
        "record {name} with a flipped byte was read without error"
    );
    assert!(
        errors
            .iter()
            .all(|m| m.contains(&name) && m.to_lowercase().contains("crc")),
        "{errors:?}"
    );
}
