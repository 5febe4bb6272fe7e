//! Paths of style references relative to a project folder, as project files store them.

use std::path::{Path, PathBuf};

/// `path` relative to `base` (both absolute), with `..` where needed; `None` when they share no root
/// (another drive on Windows), in which case callers keep the absolute path.
pub fn relative_to(path: &Path, base: &Path) -> Option<PathBuf> {
    use std::path::Component;
    fn norm(p: &Path) -> Vec<Component<'_>> {
        let mut v: Vec<Component<'_>> = Vec::new();
        for c in p.components() {
            match c {
                Component::CurDir => {}
                Component::ParentDir if matches!(v.last(), Some(Component::Normal(_))) => {
                    v.pop();
                }
                c => v.push(c),
            }
        }
        v
    }
    let (p, b) = (norm(path), norm(base));
    let root = |v: &[Component<'_>]| {
        v.iter()
            .take_while(|c| matches!(c, Component::Prefix(_) | Component::RootDir))
            .count()
    };
    let (rp, rb) = (root(&p), root(&b));
    if rp != rb || p[..rp] != b[..rb] {
        return None;
    }
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c.as_os_str());
    }
    Some(out)
}
