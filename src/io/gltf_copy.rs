//! A motion written into a copy of a user's glTF or GLB character, so that its meshes, skins,
//! materials and textures come along: how a Mixamo or game rig gets the generated motion. The copy
//! stands alone (external buffers and images are embedded) and holds one animation, this one; the
//! file's own animations are not kept.

use super::gltf::animation::push_animation;
use super::gltf::{check, pack_glb, Builder};
use super::gltf_read::GltfRig;
use super::IoError;
use crate::motion::Motion;
use base64::Engine as _;
use gltf_json as json;
use json::validation::USize64;
use std::io::Read;
use std::path::Path;

/// Write `motion`, on the character's skeleton (`io::retarget::onto`), into a copy of `source`
/// at `out`, as GLB (`binary`) or as text glTF, atomically.
pub fn write_into_copy(
    out: &Path,
    source: &Path,
    rig: &GltfRig,
    motion: &Motion,
    binary: bool,
) -> Result<(), IoError> {
    let bytes = into_copy(source, rig, motion, binary)?;
    super::write_atomic(out, &bytes)
}

fn into_copy(
    source: &Path,
    rig: &GltfRig,
    motion: &Motion,
    binary: bool,
) -> Result<Vec<u8>, IoError> {
    let bad = |m: String| IoError::invalid(source, m);
    let mut data = Vec::new();
    std::fs::File::open(source)
        .map_err(|e| IoError::io(source, e))?
        .take(super::gltf_read::MAX_FILE_BYTES + 1)
        .read_to_end(&mut data)
        .map_err(|e| IoError::io(source, e))?;
    if data.len() as u64 > super::gltf_read::MAX_FILE_BYTES {
        return Err(bad("file is larger than the glTF size limit".into()));
    }
    let gltf = ::gltf::Gltf::from_slice(&data).map_err(|e| bad(format!("not glTF: {e}")))?;
    let base = source
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let buffers = ::gltf::import_buffers(&gltf.document, Some(base), gltf.blob.clone())
        .map_err(|e| bad(format!("cannot read its buffers: {e}")))?;
    if motion.skeleton.len() != rig.nodes.len() {
        return Err(bad(format!(
            "the motion has {} joints and the character {}",
            motion.skeleton.len(),
            rig.nodes.len()
        )));
    }
    let local = node_space(motion, rig);
    check(&local).map_err(|e| bad(e.to_string()))?;
    let mut root = gltf.document.into_json();
    for img in root.images.iter_mut() {
        let Some(uri) = img.uri.clone().filter(|u| !u.starts_with("data:")) else {
            continue;
        };
        let file = base.join(percent_decode(&uri));
        let bytes = std::fs::read(&file).map_err(|e| IoError::io(&file, e))?;
        let mime = match file.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("png") => "image/png",
            _ => "image/jpeg",
        };
        img.uri = Some(data_uri(mime, &bytes));
    }
    // A GLB holds one binary chunk, buffer 0: every buffer's bytes go into it, in turn, and the
    // animation after them. A text glTF keeps its buffers, each as a data URI, and the animation
    // gets one of its own.
    let (bin, buffer) = if binary {
        let mut bin = Vec::new();
        let mut starts = Vec::new();
        for b in &buffers {
            while !bin.len().is_multiple_of(4) {
                bin.push(0);
            }
            starts.push(bin.len() as u64);
            bin.extend_from_slice(&b.0);
        }
        for v in root.buffer_views.iter_mut() {
            let start = starts.get(v.buffer.value()).copied().unwrap_or(0);
            v.byte_offset = Some(USize64(start + v.byte_offset.map_or(0, |o| o.0)));
            v.buffer = json::Index::new(0);
        }
        root.buffers.truncate(1);
        if root.buffers.is_empty() {
            root.buffers.push(json::Buffer {
                byte_length: USize64(0),
                name: None,
                uri: None,
                extensions: None,
                extras: Default::default(),
            });
        }
        root.buffers[0].uri = None;
        (bin, 0)
    } else {
        for (i, b) in root.buffers.iter_mut().enumerate() {
            if !b.uri.as_deref().is_some_and(|u| u.starts_with("data:")) {
                b.uri = Some(data_uri("application/octet-stream", &buffers[i].0));
            }
        }
        (Vec::new(), root.buffers.len() as u32)
    };
    root.animations.clear();
    let mut b = Builder { root, bin, buffer };
    push_animation(&mut b, &local, &rig.nodes).map_err(|e| bad(e.to_string()))?;
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    let len = USize64(b.bin.len() as u64);
    if binary {
        b.root.buffers[0].byte_length = len;
    } else {
        b.root.push(json::Buffer {
            byte_length: len,
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
    }
    let Builder {
        mut root,
        bin,
        buffer,
    } = b;
    if !binary {
        root.buffers[buffer as usize].uri = Some(data_uri("application/octet-stream", &bin));
    }
    if binary {
        pack_glb(&root, Some(bin)).map_err(|e| bad(e.to_string()))
    } else {
        root.to_string_pretty()
            .map(String::into_bytes)
            .map_err(|e| bad(format!("JSON serialization failed: {e}")))
    }
}

/// `motion` with the transform above the root taken out again and every length in the file's
/// own units (times 100, since the animation writer turns centimetres into metres): what the
/// character's nodes hold.
fn node_space(motion: &Motion, rig: &GltfRig) -> Motion {
    let mut m = motion.clone();
    let s = rig.above_scale;
    let inv = rig.above_rotation.inverse();
    let lift = rig.above_translation * 100.0;
    for j in &mut m.skeleton.joints {
        j.offset /= s;
        j.end_site = j.end_site.map(|e| e / s);
    }
    for f in 0..m.num_frames() {
        let r = m.rotations_mut(f);
        r[0] = (inv * r[0]).normalize();
        let t = m.translations_mut(f);
        t[0] = inv * (t[0] - lift) / s;
        for v in t.iter_mut().skip(1) {
            *v /= s;
        }
    }
    m
}

fn data_uri(mime: &str, bytes: &[u8]) -> String {
    let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
    format!("data:{mime};base64,{b64}")
}

/// `%20` and the like in a relative URI, as files are named on disk.
fn percent_decode(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}
