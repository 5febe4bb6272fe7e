//! A project's saved take: the generated motion kept beside the project file (`shot.json` →
//! `shot.take.safetensors`), so reopening shows it without generating again. It carries the
//! conditions it was generated from; a take of other conditions (the document was edited and saved
//! without a new take, or the file belongs to another document) is reported stale, not shown as the
//! document's motion.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

use super::ProjectError;
use crate::io::{f32s_from_le, f32s_to_le};
use crate::motion::{rig, Motion, MAX_FRAMES};
use crate::timeline::CompiledTimeline;

const FORMAT: &str = "flexmogen-take";
const META_FORMAT: &str = "format";
const META_CONDITIONS: &str = "conditions";
const META_FPS: &str = "fps";
const META_JOINTS: &str = "joints";

/// Where the take of `project` lives.
pub fn take_path(project: &Path) -> PathBuf {
    project.with_extension("take.safetensors")
}

/// What identifies the conditions of a take: the compiled document, with references relative to the
/// project folder so a moved project keeps its take. Compared as text, within this build's format.
pub fn fingerprint(c: &CompiledTimeline, project_dir: Option<&Path>) -> String {
    let mut c = c.clone();
    if let Some(dir) = project_dir {
        let dir = normalized(dir);
        let rel = |p: &mut PathBuf| {
            let n = normalized(p);
            *p = n.strip_prefix(&dir).map_or(n.clone(), Path::to_path_buf);
        };
        c.style.iter_mut().for_each(|s| rel(&mut s.reference));
        for lane in c.parts.0.iter_mut() {
            lane.iter_mut().for_each(|s| rel(&mut s.reference));
        }
    }
    format!("{c:?}")
}

/// `a/b/../c` as `a/c`, without touching the disk (a reference written relative to a project
/// folder resolves through `..`).
fn normalized(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::ParentDir if out.file_name().is_some() => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// A take read back.
#[derive(Clone, Debug)]
pub struct SavedTake {
    pub motion: Motion,
    /// [`fingerprint`] of the conditions it was generated from.
    pub conditions: String,
    /// The model's latent of it (shape, values), when the generator gave one: inpainting after an
    /// edit keeps the rest of the take.
    pub latent: Option<(Vec<usize>, Vec<f32>)>,
}

/// Writes the take atomically.
pub fn save_take(
    path: &Path,
    motion: &Motion,
    conditions: &str,
    latent: Option<&(Vec<usize>, Vec<f32>)>,
) -> Result<(), ProjectError> {
    let invalid = |message: String| ProjectError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let (f, j) = (motion.num_frames(), motion.skeleton.len());
    let rot = f32s_to_le(motion.rotations.iter().flat_map(|q| q.to_array()));
    let tra = f32s_to_le(motion.translations.iter().flat_map(|t| t.to_array()));
    let rv =
        TensorView::new(Dtype::F32, vec![f, j, 4], &rot).map_err(|e| invalid(e.to_string()))?;
    let tv =
        TensorView::new(Dtype::F32, vec![f, j, 3], &tra).map_err(|e| invalid(e.to_string()))?;
    let names: Vec<&str> = motion.skeleton.names().collect();
    let meta = HashMap::from([
        (META_FORMAT.to_string(), FORMAT.to_string()),
        (META_CONDITIONS.to_string(), conditions.to_string()),
        (META_FPS.to_string(), motion.fps.to_string()),
        (META_JOINTS.to_string(), names.join(",")),
    ]);
    let lat = latent.map(|(shape, v)| (shape.clone(), f32s_to_le(v.iter().copied())));
    let mut views = vec![("rotations", rv), ("translations", tv)];
    if let Some((shape, bytes)) = &lat {
        let v = TensorView::new(Dtype::F32, shape.clone(), bytes)
            .map_err(|e| invalid(e.to_string()))?;
        views.push(("latent", v));
    }
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| invalid(e.to_string()))?;
    crate::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Reads a take; `Ok(None)` when the project has none. A damaged or foreign file is an error naming
/// it (the project itself still opens).
pub fn load_take(path: &Path) -> Result<Option<SavedTake>, ProjectError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(ProjectError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let invalid = |message: String| ProjectError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| invalid(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    if meta.get(META_FORMAT).map(String::as_str) != Some(FORMAT) {
        return Err(invalid("not a FlexMoGen take".into()));
    }
    let skeleton = rig::skeleton();
    let names: Vec<&str> = skeleton.names().collect();
    if meta.get(META_JOINTS).map(String::as_str) != Some(names.join(",").as_str()) {
        return Err(invalid(
            "the take is on another skeleton than this model's".into(),
        ));
    }
    let fps: f32 = meta
        .get(META_FPS)
        .and_then(|s| s.parse().ok())
        .filter(|f: &f32| f.is_finite() && *f > 0.0 && *f <= 1000.0)
        .ok_or_else(|| invalid("no valid frame rate".into()))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| invalid(e.to_string()))?;
    let j = skeleton.len();
    let read = |name: &str, width: usize| -> Result<Vec<f32>, ProjectError> {
        let v = st
            .tensor(name)
            .map_err(|e| invalid(format!("{name}: {e}")))?;
        let shape = v.shape();
        if v.dtype() != Dtype::F32
            || shape.len() != 3
            || shape[1] != j
            || shape[2] != width
            || shape[0] > MAX_FRAMES as usize
        {
            return Err(invalid(format!(
                "{name}: unexpected {:?} {shape:?}",
                v.dtype()
            )));
        }
        let vals = f32s_from_le(v.data());
        if let Some(i) = vals.iter().position(|x| !x.is_finite()) {
            return Err(invalid(format!("{name}: value {i} is not a finite number")));
        }
        Ok(vals)
    };
    let rot = read("rotations", 4)?;
    let tra = read("translations", 3)?;
    if rot.len() / 4 != tra.len() / 3 {
        return Err(invalid(
            "rotations and translations differ in length".into(),
        ));
    }
    let motion = Motion {
        skeleton,
        fps,
        rotations: rot
            .chunks_exact(4)
            .map(|q| Quat::from_xyzw(q[0], q[1], q[2], q[3]))
            .collect(),
        translations: tra
            .chunks_exact(3)
            .map(|t| Vec3::new(t[0], t[1], t[2]))
            .collect(),
    };
    // A latent that is not a finite (1, tokens, channels) f32 tensor is left out: the take still
    // shows, and the next edit regenerates it all.
    let latent = st.tensor("latent").ok().and_then(|v| {
        let shape = v.shape().to_vec();
        let ok = v.dtype() == Dtype::F32 && shape.len() == 3 && shape[0] == 1;
        let vals = f32s_from_le(v.data());
        (ok && vals.iter().all(|x| x.is_finite())).then_some((shape, vals))
    });
    Ok(Some(SavedTake {
        motion,
        conditions: meta.get(META_CONDITIONS).cloned().unwrap_or_default(),
        latent,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_compare_by_where_they_lead() {
        assert_eq!(
            normalized(Path::new("/tmp/p/../../work/a.bvh")),
            Path::new("/work/a.bvh")
        );
        assert_eq!(normalized(Path::new("../x/./y")), Path::new("../x/y"));
    }

    #[test]
    fn a_take_round_trips_exactly_and_a_foreign_file_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = take_path(&d.path().join("shot.json"));
        assert_eq!(p.file_name().unwrap(), "shot.take.safetensors");
        assert!(load_take(&p).unwrap().is_none());
        let mut m = Motion::rest(rig::skeleton(), 30.0, 5);
        m.rotations[7] = Quat::from_rotation_y(0.3);
        m.translations[0] = Vec3::new(0.1, 0.9, -2.0);
        let latent = (vec![1, 2, 3], vec![0.5f32, -1.0, 2.0, 0.0, 1.5, 3.0]);
        save_take(&p, &m, "conditions A", Some(&latent)).unwrap();
        let t = load_take(&p).unwrap().unwrap();
        assert_eq!(t.latent.as_ref(), Some(&latent));
        assert_eq!(t.conditions, "conditions A");
        assert_eq!(t.motion.rotations, m.rotations);
        assert_eq!(t.motion.translations, m.translations);
        assert_eq!(t.motion.fps, 30.0);
        std::fs::write(&p, b"not a take").unwrap();
        let e = load_take(&p).unwrap_err().to_string();
        assert!(e.contains("shot.take.safetensors"), "{e}");
    }
}
