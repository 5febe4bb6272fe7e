//! What the app keeps between sessions, beside the documents: recent projects, the styles imported
//! into the library, and the viewport's overlays. One small JSON file next to the recovery file
//! (`$XDG_STATE_HOME/flexmogen/app_state.json`), written atomically off the UI thread when it changes.
//! A file that cannot be read is reported and replaced by the next write; the documents never depend
//! on it.

use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AppState {
    /// Most recent first.
    pub recent: Vec<PathBuf>,
    /// Folders the app's file browser chose files in, most recent first.
    pub recent_folders: Vec<PathBuf>,
    /// Absolute paths of the clips the user imported (checked again at start).
    pub imported_styles: Vec<PathBuf>,
    pub ghosts: Option<bool>,
    pub follow: Option<bool>,
    pub time_unit: Option<super::timeline_widget::TimeUnit>,
    pub show_trajectory: Option<bool>,
    /// "Regenerate automatically after edits", as the user last set it.
    pub auto_generate: Option<bool>,
    pub snap: Option<bool>,
    /// Snapping to whole seconds as well.
    pub snap_seconds: Option<bool>,
}

/// The state file beside the recovery file.
pub fn default_path() -> PathBuf {
    crate::timeline::project::recovery_path().with_file_name("app_state.json")
}

/// Reads the state; a missing file is the default state.
pub fn load(path: &Path) -> Result<AppState, String> {
    match std::fs::read_to_string(path) {
        Ok(t) => serde_json::from_str(&t).map_err(|e| format!("{}: {e}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(AppState::default()),
        Err(e) => Err(format!("{}: {e}", path.display())),
    }
}

/// Writes the state atomically, creating its folder.
pub fn save(path: &Path, state: &AppState) -> Result<(), String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(state).expect("state serializes");
    crate::io::write_atomic(path, text.as_bytes()).map_err(|e| e.to_string())
}

/// Writes states off the UI thread in the order they were asked for: a thread that starts late
/// never puts an older state over a newer one.
#[derive(Default)]
pub struct Writer {
    asked: u64,
    written: std::sync::Arc<std::sync::Mutex<u64>>,
}

impl Writer {
    pub fn save_later(&mut self, path: PathBuf, state: AppState) {
        self.asked += 1;
        let (seq, written) = (self.asked, self.written.clone());
        std::thread::spawn(move || {
            let mut last = written.lock().expect("state writer");
            if *last > seq {
                return;
            }
            if let Err(e) = save(&path, &state) {
                eprintln!("warning: app settings not saved: {e}");
            }
            *last = seq;
        });
    }
}
