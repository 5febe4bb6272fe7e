//! Files in and out: BVH, retargeting onto the model skeleton, glTF, the data set.

pub mod atomic;
pub mod bvh;
pub mod dataset;
pub mod error;
pub mod gltf;
pub mod gltf_copy;
pub mod gltf_read;
pub mod retarget;

pub use atomic::{check_writable, write_atomic};
pub use error::{f32s_from_le, f32s_to_le, said_once, IoError};

/// The formats motion is exported in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MotionFormat {
    Bvh,
    Glb,
    Gltf,
}

impl MotionFormat {
    pub const ALL: [MotionFormat; 3] = [MotionFormat::Bvh, MotionFormat::Glb, MotionFormat::Gltf];

    /// The format's usual name, as menus show it.
    pub fn name(self) -> &'static str {
        match self {
            MotionFormat::Bvh => "BVH",
            MotionFormat::Glb => "GLB",
            MotionFormat::Gltf => "glTF",
        }
    }

    pub fn extension(self) -> &'static str {
        match self {
            MotionFormat::Bvh => "bvh",
            MotionFormat::Glb => "glb",
            MotionFormat::Gltf => "gltf",
        }
    }

    /// The format named by `path`'s extension (any case).
    pub fn from_path(path: &Path) -> Result<Self, IoError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "bvh" => Ok(MotionFormat::Bvh),
            "glb" => Ok(MotionFormat::Glb),
            "gltf" => Ok(MotionFormat::Gltf),
            _ => Err(IoError::invalid(
                path,
                "unsupported output format (use .bvh, .glb or .gltf)",
            )),
        }
    }
}

/// Export `motion` (atomically). The app and the CLI both write through here, so the same motion
/// gives the same bytes from either.
pub fn export_motion(
    path: &Path,
    format: MotionFormat,
    motion: &crate::motion::Motion,
) -> Result<(), IoError> {
    match format {
        MotionFormat::Bvh => bvh::write_file(path, motion, &bvh::default_layout(&motion.skeleton)),
        MotionFormat::Glb => gltf::write_glb(path, motion),
        MotionFormat::Gltf => gltf::write_gltf(path, motion),
    }
}

/// Export `motion` (on the model skeleton) on `character`'s skeleton: into a copy of its file when
/// it is a glTF character and the format is glTF (so its mesh and skin come along), else as a file
/// of its joints. The app and the CLI both write through here.
pub fn export_on_character(
    path: &Path,
    format: MotionFormat,
    motion: &crate::motion::Motion,
    character: &retarget::Character,
) -> Result<crate::motion::Motion, IoError> {
    let on = retarget::onto(character, motion)?;
    match (&character.file, format) {
        (retarget::CharacterFile::Gltf(rig), MotionFormat::Glb | MotionFormat::Gltf) => {
            gltf_copy::write_into_copy(
                path,
                &character.path,
                rig,
                &on,
                format == MotionFormat::Glb,
            )?
        }
        _ => export_motion(path, format, &on)?,
    }
    Ok(on)
}

use std::path::Path;
