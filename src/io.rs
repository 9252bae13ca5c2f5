//! Files: read-only memory maps of weights and checkpoints, and atomic writes of outputs.
//!
//! The only module outside `gpu/` and `ffi/` with `unsafe`: mapping a file is unsafe in Rust because
//! another process could change it underneath the map.

use crate::{Error, Result};
use memmap2::Mmap;
use std::path::Path;

/// A file mapped read-only and private. Dereferences to its bytes.
#[derive(Debug)]
pub struct MappedFile {
    map: Mmap,
}

impl MappedFile {
    /// Maps `path`; errors name the path.
    pub fn open(path: &Path) -> Result<MappedFile> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path.display(), e))?;
        // SAFETY: read-only private map; stdgen never writes the file, and a concurrent truncation by another
        // process is outside what any memory-mapped loader can defend against.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| Error::io(path.display(), e))?;
        Ok(MappedFile { map })
    }

    /// Drops this process's resident pages of the mapping; they are read from the file again on the next
    /// access. A loader that has uploaded what it read calls this so host memory stays near one copy of the
    /// data rather than the copy plus the touched file pages. Best effort: errors are ignored.
    pub fn release_pages(&self) {
        #[cfg(unix)]
        // SAFETY: the map is private and read-only, so no page holds anything but the file's bytes:
        // discarding them loses nothing, and slices borrowed from the map stay valid (they refault).
        let _ = unsafe {
            self.map
                .unchecked_advise(memmap2::UncheckedAdvice::DontNeed)
        };
    }
}

impl std::ops::Deref for MappedFile {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        &self.map
    }
}

impl AsRef<[u8]> for MappedFile {
    fn as_ref(&self) -> &[u8] {
        &self.map
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a reader never
/// sees a partial file and a failure leaves nothing behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path.file_name().ok_or_else(|| {
        Error::invalid(format!("output path '{}' has no file name", path.display()))
    })?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        // Name the path the caller gave: the temporary file is ours.
        Error::io(path.display(), e)
    })?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path.display(), e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_names_the_callers_path_and_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("stdgen-io-{}", std::process::id()));
        let path = dir.join("missing-folder").join("out.glb");
        let e = write_atomic(&path, b"x").unwrap_err();
        assert!(matches!(e, Error::Io(_)), "{e}");
        assert!(e.message().starts_with(&path.display().to_string()), "{e}");
        assert!(!path.exists());
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("ok.bin");
        write_atomic(&ok, b"abc").unwrap();
        assert_eq!(std::fs::read(&ok).unwrap(), b"abc");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
