//! Files in and out: BVH, retargeting onto the model skeleton, glTF, the data set.

pub mod bvh;
pub mod dataset;
pub mod error;
pub mod gltf;
pub mod retarget;

pub use error::IoError;

use std::io::Write;
use std::path::Path;

/// Write a file atomically: a temp file beside it, flushed and synced, then renamed over the target.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| IoError::io(path, e))?;
    tmp.write_all(bytes).map_err(|e| IoError::io(path, e))?;
    tmp.as_file().sync_all().map_err(|e| IoError::io(path, e))?;
    tmp.persist(path).map_err(|e| IoError::io(path, e.error))?;
    Ok(())
}
