//! Every user-level command and its keyboard shortcut, declared in ONE table ([`BINDINGS`]) like
//! rerun's `re_ui/src/command.rs`. Menus are generated from the same table, so a menu entry and its
//! shortcut can never disagree. Widgets never act on commands themselves: they send an
//! [`AppCommand`] over the app's channel, drained once per frame.

use std::path::PathBuf;

use eframe::egui::{self, Key, KeyboardShortcut, Modifiers};

use crate::io::MotionFormat;
use crate::timeline::Edit;

/// Commands that have a name, a menu entry and (maybe) a shortcut.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum UICommand {
    New,
    Open,
    Save,
    SaveAs,
    /// One entry per [`MotionFormat::ALL`].
    Export(MotionFormat),
    ImportStyle,
    /// Choose a character (a BVH or glTF rig) that exports put the motion on.
    ChooseCharacter,
    /// Export on the model skeleton again.
    ClearCharacter,
    Undo,
    Redo,
    Duplicate,
    /// The selected clips to the app's clipboard, with their lanes.
    Copy,
    /// The clipboard's clips at the playhead.
    Paste,
    SplitAtPlayhead,
    Delete,
    SelectAll,
    PlayPause,
    StepBack,
    StepForward,
    StepBack10,
    StepForward10,
    GoToStart,
    GoToEnd,
    /// A marker at the playhead.
    AddMarker,
    NextMarker,
    PreviousMarker,
    FrameViewport,
    CycleTimeUnit,
    ToggleSnap,
    Generate,
    /// Show the previous take in place of the current one (A/B), and back.
    CompareTakes,
    ShowShortcuts,
    AboutModel,
}

/// Which top-level menu a command is listed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Menu {
    File,
    Edit,
    View,
    Playback,
    Help,
}

impl UICommand {
    /// Every command, in menu order: one export entry per [`MotionFormat::ALL`], so a new format
    /// reaches the menu without a count to update.
    pub const ALL: [UICommand;
        UICommand::BEFORE_EXPORT.len() + MotionFormat::ALL.len() + UICommand::AFTER_EXPORT.len()] =
        UICommand::in_menu_order();

    const BEFORE_EXPORT: [UICommand; 7] = [
        UICommand::New,
        UICommand::Open,
        UICommand::Save,
        UICommand::SaveAs,
        UICommand::ImportStyle,
        UICommand::ChooseCharacter,
        UICommand::ClearCharacter,
    ];

    const AFTER_EXPORT: [UICommand; 25] = [
        UICommand::Undo,
        UICommand::Redo,
        UICommand::Copy,
        UICommand::Paste,
        UICommand::Duplicate,
        UICommand::SplitAtPlayhead,
        UICommand::Delete,
        UICommand::SelectAll,
        UICommand::Generate,
        UICommand::CompareTakes,
        UICommand::CycleTimeUnit,
        UICommand::ToggleSnap,
        UICommand::FrameViewport,
        UICommand::PlayPause,
        UICommand::StepBack,
        UICommand::StepForward,
        UICommand::StepBack10,
        UICommand::StepForward10,
        UICommand::GoToStart,
        UICommand::GoToEnd,
        UICommand::AddMarker,
        UICommand::NextMarker,
        UICommand::PreviousMarker,
        UICommand::ShowShortcuts,
        UICommand::AboutModel,
    ];

    const fn in_menu_order<const N: usize>() -> [UICommand; N] {
        let mut out = [UICommand::New; N];
        let mut n = 0;
        let mut i = 0;
        while i < Self::BEFORE_EXPORT.len() {
            out[n] = Self::BEFORE_EXPORT[i];
            n += 1;
            i += 1;
        }
        i = 0;
        while i < MotionFormat::ALL.len() {
            out[n] = UICommand::Export(MotionFormat::ALL[i]);
            n += 1;
            i += 1;
        }
        i = 0;
        while i < Self::AFTER_EXPORT.len() {
            out[n] = Self::AFTER_EXPORT[i];
            n += 1;
            i += 1;
        }
        assert!(n == N, "UICommand::ALL's length is the three lists'");
        out
    }

    /// Menu text.
    pub fn text(self) -> &'static str {
        match self {
            UICommand::New => "New",
            UICommand::Open => "Open…",
            UICommand::Save => "Save",
            UICommand::SaveAs => "Save As…",
            UICommand::Export(f) => match f {
                MotionFormat::Bvh => "Export BVH…",
                MotionFormat::Glb => "Export GLB…",
                MotionFormat::Gltf => "Export glTF…",
            },
            UICommand::ImportStyle => "Import style clip…",
            UICommand::ChooseCharacter => "Character…",
            UICommand::ClearCharacter => "Export on the model skeleton",
            UICommand::Undo => "Undo",
            UICommand::Redo => "Redo",
            UICommand::Duplicate => "Duplicate",
            UICommand::Copy => "Copy clips",
            UICommand::Paste => "Paste clips at the playhead",
            UICommand::SplitAtPlayhead => "Split at playhead",
            UICommand::Delete => "Delete",
            UICommand::SelectAll => "Select all",
            UICommand::PlayPause => "Play / pause",
            UICommand::StepBack => "Step back one frame",
            UICommand::StepForward => "Step forward one frame",
            UICommand::StepBack10 => "Step back 10 frames",
            UICommand::StepForward10 => "Step forward 10 frames",
            UICommand::GoToStart => "Go to start",
            UICommand::GoToEnd => "Go to end",
            UICommand::AddMarker => "Add a marker at the playhead",
            UICommand::NextMarker => "Go to the next marker",
            UICommand::PreviousMarker => "Go to the previous marker",
            UICommand::FrameViewport => "Frame character in viewport",
            UICommand::CycleTimeUnit => "Ruler: frames / seconds / timecode",
            UICommand::ToggleSnap => "Snapping",
            UICommand::Generate => "Generate",
            UICommand::CompareTakes => "Compare with the previous take (A/B)",
            UICommand::ShowShortcuts => "Keyboard shortcuts",
            UICommand::AboutModel => "About this model…",
        }
    }

    pub fn menu(self) -> Menu {
        use UICommand::*;
        match self {
            New | Open | Save | SaveAs | Export(_) | ImportStyle | ChooseCharacter
            | ClearCharacter => Menu::File,
            Undo | Redo | Copy | Paste | Duplicate | SplitAtPlayhead | Delete | SelectAll
            | Generate => Menu::Edit,
            CycleTimeUnit | ToggleSnap | FrameViewport | CompareTakes => Menu::View,
            PlayPause | StepBack | StepForward | StepBack10 | StepForward10 | GoToStart
            | GoToEnd | NextMarker | PreviousMarker => Menu::Playback,
            AddMarker => Menu::Edit,
            ShowShortcuts | AboutModel => Menu::Help,
        }
    }

    /// Commands whose shortcuts a focused text field handles itself (its own undo, select all).
    pub fn is_text_editing(self) -> bool {
        matches!(
            self,
            UICommand::Undo
                | UICommand::Redo
                | UICommand::SelectAll
                | UICommand::Copy
                | UICommand::Paste
        )
    }

    /// The first shortcut bound to this command (the one menus show).
    pub fn primary_shortcut(self) -> Option<KeyboardShortcut> {
        BINDINGS
            .iter()
            .find(|b| b.command == self)
            .map(|b| b.shortcut)
    }
}

/// One row of the shortcut table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Binding {
    pub command: UICommand,
    pub shortcut: KeyboardShortcut,
}

const fn bind(command: UICommand, modifiers: Modifiers, key: Key) -> Binding {
    Binding {
        command,
        shortcut: KeyboardShortcut::new(modifiers, key),
    }
}

const NONE: Modifiers = Modifiers::NONE;
const CMD: Modifiers = Modifiers::COMMAND;
const SHIFT: Modifiers = Modifiers::SHIFT;
const CMD_SHIFT: Modifiers = Modifiers::COMMAND.plus(Modifiers::SHIFT);

/// THE shortcut table. A command may have several rows (redo: ctrl+shift+z and ctrl+y); the first row
/// is the one menus show.
pub const BINDINGS: &[Binding] = &[
    bind(UICommand::New, CMD, Key::N),
    bind(UICommand::Open, CMD, Key::O),
    bind(UICommand::Save, CMD, Key::S),
    bind(UICommand::SaveAs, CMD_SHIFT, Key::S),
    bind(UICommand::Export(MotionFormat::Bvh), CMD, Key::E),
    bind(UICommand::ImportStyle, CMD, Key::I),
    bind(UICommand::Undo, CMD, Key::Z),
    bind(UICommand::Redo, CMD_SHIFT, Key::Z),
    bind(UICommand::Redo, CMD, Key::Y),
    bind(UICommand::Duplicate, CMD, Key::D),
    bind(UICommand::Copy, CMD, Key::C),
    bind(UICommand::Paste, CMD, Key::V),
    bind(UICommand::SplitAtPlayhead, NONE, Key::S),
    bind(UICommand::Delete, NONE, Key::Delete),
    bind(UICommand::Delete, NONE, Key::Backspace),
    bind(UICommand::SelectAll, CMD, Key::A),
    bind(UICommand::PlayPause, NONE, Key::Space),
    bind(UICommand::StepBack, NONE, Key::ArrowLeft),
    bind(UICommand::StepForward, NONE, Key::ArrowRight),
    bind(UICommand::StepBack10, SHIFT, Key::ArrowLeft),
    bind(UICommand::StepForward10, SHIFT, Key::ArrowRight),
    bind(UICommand::GoToStart, NONE, Key::Home),
    bind(UICommand::GoToEnd, NONE, Key::End),
    bind(UICommand::AddMarker, NONE, Key::M),
    bind(UICommand::NextMarker, SHIFT, Key::M),
    bind(UICommand::PreviousMarker, CMD_SHIFT, Key::M),
    bind(UICommand::FrameViewport, NONE, Key::F),
    bind(UICommand::Generate, CMD, Key::G),
    bind(UICommand::CompareTakes, NONE, Key::B),
    bind(UICommand::ShowShortcuts, NONE, Key::F1),
];

/// Bare keys (no ctrl/cmd/alt) type text, so they are ignored while a text field has focus; shift
/// alone does not make a key safe (shift+← selects text).
pub fn is_bare(shortcut: &KeyboardShortcut) -> bool {
    let m = shortcut.modifiers;
    !(m.command || m.ctrl || m.mac_cmd || m.alt || matches!(shortcut.logical_key, Key::F1))
}

/// Number of modifiers, to try the most specific shortcut first: egui's logical matching lets a
/// pattern without shift match a press with shift, so ctrl+z would otherwise eat ctrl+shift+z.
fn specificity(m: Modifiers) -> u8 {
    u8::from(m.shift) + u8::from(m.alt) + u8::from(m.command || m.ctrl || m.mac_cmd)
}

/// Consume this frame's shortcut presses and return their commands. `typing` (a text field has
/// keyboard focus) disables bare-key shortcuts so the keys reach the text field.
pub fn consume_shortcuts(input: &mut egui::InputState, typing: bool) -> Vec<UICommand> {
    let mut order: Vec<&Binding> = BINDINGS.iter().collect();
    order.sort_by_key(|b| std::cmp::Reverse(specificity(b.shortcut.modifiers)));
    let mut out = Vec::new();
    for b in order {
        if typing && (is_bare(&b.shortcut) || b.command.is_text_editing()) {
            continue;
        }
        if input.consume_shortcut(&b.shortcut) {
            out.push(b.command);
        }
    }
    // The windowing layer turns ctrl+C and ctrl+V into copy and paste events, not key presses.
    if !typing {
        input.events.retain(|e| match e {
            egui::Event::Copy => {
                out.push(UICommand::Copy);
                false
            }
            egui::Event::Paste(_) => {
                out.push(UICommand::Paste);
                false
            }
            _ => true,
        });
    }
    out
}

/// What widgets ask the app to do. Paths are `Option`s: `None` opens a file dialog (off the UI thread)
/// that sends the same command back with `Some(path)`, so everything behind a dialog is also reachable
/// with a path (tests, and machines without a portal).
#[derive(Clone, Debug, PartialEq)]
pub enum AppCommand {
    Ui(UICommand),
    /// One undo step.
    Edit(Edit),
    /// The running total of a drag, applied to the state at drag start (see `Editor::update_gesture`).
    GestureUpdate(Edit),
    GestureEnd,
    GestureCancel,
    /// Snap to a grid every N frames as well (the frame rate: seconds); 0 for none.
    SetSnapGrid(u32),
    /// Add a text clip and open its prompt for typing (double-click on a text lane).
    AddTextClipAndEdit {
        track: usize,
        start: i64,
        end: i64,
    },
    Open(Option<PathBuf>),
    SaveAs(Option<PathBuf>),
    Export(MotionFormat, Option<PathBuf>),
    ImportStyle(Option<PathBuf>),
    /// The character exports put the motion on (`io::retarget::Character`), read off the UI thread.
    SetCharacter(Option<PathBuf>),
    /// Files dropped from the file manager: projects open, BVH files join the library and, when
    /// dropped on a style lane at a frame, become clips there once they pass the check.
    DropFiles {
        paths: Vec<PathBuf>,
        target: Option<(crate::timeline::LaneId, i64)>,
    },
    /// A fresh random seed (one undo step, as every sampler change).
    NewSeed,
    CancelGeneration,
    SetAutoGenerate(bool),
    /// Answer of the recovery modal.
    Restore(bool),
    /// Answer of the unsaved-changes modal.
    Confirm(Confirmation),
    /// Close the window (through the unsaved-changes guard).
    Quit,
    /// A file dialog came back without a path.
    DialogClosed,
    /// The desktop's file dialog came back empty at once: there is none, so the app's own browser
    /// opens (and serves every later dialog).
    NoPortal(Dialog),
    /// The app's browser chose a file for this purpose.
    BrowserChose(Dialog, PathBuf),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Confirmation {
    Save,
    Discard,
    Cancel,
}

/// What a file chooser is for; the chosen path becomes this command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dialog {
    OpenProject,
    SaveProject,
    ImportStyle,
    Character,
    Export(MotionFormat),
}

impl Dialog {
    pub fn command(self, path: PathBuf) -> AppCommand {
        match self {
            Dialog::OpenProject => AppCommand::Open(Some(path)),
            Dialog::SaveProject => AppCommand::SaveAs(Some(path)),
            Dialog::ImportStyle => AppCommand::ImportStyle(Some(path)),
            Dialog::Character => AppCommand::SetCharacter(Some(path)),
            Dialog::Export(f) => AppCommand::Export(f, Some(path)),
        }
    }

    pub fn title(self) -> String {
        match self {
            Dialog::OpenProject => "Open project".into(),
            Dialog::SaveProject => "Save project as".into(),
            Dialog::ImportStyle => "Import a style clip".into(),
            Dialog::Character => "Choose a character (BVH or glTF rig)".into(),
            Dialog::Export(f) => format!("Export motion ({})", f.extension()),
        }
    }

    /// The confirm button's text.
    pub fn action(self) -> &'static str {
        match self {
            Dialog::OpenProject => "Open",
            Dialog::SaveProject => "Save",
            Dialog::ImportStyle => "Import",
            Dialog::Character => "Use",
            Dialog::Export(_) => "Export",
        }
    }

    /// The file types listed (others with "Show all files").
    pub fn extensions(self) -> &'static [&'static str] {
        match self {
            Dialog::OpenProject | Dialog::SaveProject => &["json"],
            Dialog::ImportStyle => &["bvh"],
            Dialog::Character => &["bvh", "glb", "gltf"],
            Dialog::Export(MotionFormat::Bvh) => &["bvh"],
            Dialog::Export(MotionFormat::Glb) => &["glb"],
            Dialog::Export(MotionFormat::Gltf) => &["gltf"],
        }
    }

    /// Writes a new file (Save, Export) rather than reading one.
    pub fn writes(self) -> bool {
        matches!(self, Dialog::SaveProject | Dialog::Export(_))
    }

    pub fn default_name(self) -> String {
        match self {
            Dialog::SaveProject => "project.json".into(),
            Dialog::Export(f) => format!("motion.{}", f.extension()),
            Dialog::OpenProject | Dialog::ImportStyle | Dialog::Character => String::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn no_shortcut_is_bound_twice() {
        let mut seen = HashSet::new();
        for b in BINDINGS {
            let m = b.shortcut.modifiers;
            let key = (m.shift, m.alt, m.command, b.shortcut.logical_key);
            assert!(seen.insert(key), "{:?} bound twice", b.shortcut);
        }
    }

    #[test]
    fn every_bound_command_is_listed() {
        for b in BINDINGS {
            assert!(UICommand::ALL.contains(&b.command));
        }
        let all: HashSet<_> = UICommand::ALL.iter().collect();
        assert_eq!(all.len(), UICommand::ALL.len());
    }

    fn press(ctx: &egui::Context, modifiers: Modifiers, key: Key, typing: bool) -> Vec<UICommand> {
        let mut raw = egui::RawInput::default();
        raw.events.push(egui::Event::ModifiersChanged(modifiers));
        raw.events.push(egui::Event::Key {
            key,
            physical_key: None,
            pressed: true,
            repeat: false,
            modifiers,
        });
        let mut got = Vec::new();
        let mut out = ctx.run_ui(raw, |ui| {
            got = ui.input_mut(|i| consume_shortcuts(i, typing));
        });
        out.textures_delta.clear();
        got
    }

    #[test]
    fn shortcuts_dispatch_and_bare_keys_are_ignored_while_typing() {
        let ctx = egui::Context::default();
        assert_eq!(
            press(&ctx, NONE, Key::Space, false),
            vec![UICommand::PlayPause]
        );
        assert_eq!(press(&ctx, NONE, Key::Space, true), vec![]);
        assert_eq!(press(&ctx, NONE, Key::S, true), vec![]);
        assert_eq!(press(&ctx, NONE, Key::Delete, true), vec![]);
        assert_eq!(press(&ctx, SHIFT, Key::ArrowLeft, true), vec![]);
        // Modified shortcuts still work while typing (save while editing a prompt).
        assert_eq!(press(&ctx, CMD, Key::S, true), vec![UICommand::Save]);
        // The text field's own undo wins while typing.
        assert_eq!(press(&ctx, CMD, Key::Z, true), vec![]);
    }

    #[test]
    fn the_more_specific_shortcut_wins() {
        let ctx = egui::Context::default();
        assert_eq!(press(&ctx, CMD_SHIFT, Key::Z, false), vec![UICommand::Redo]);
        assert_eq!(press(&ctx, CMD, Key::Z, false), vec![UICommand::Undo]);
        assert_eq!(
            press(&ctx, CMD_SHIFT, Key::S, false),
            vec![UICommand::SaveAs]
        );
        assert_eq!(press(&ctx, CMD, Key::S, false), vec![UICommand::Save]);
        assert_eq!(
            press(&ctx, NONE, Key::S, false),
            vec![UICommand::SplitAtPlayhead]
        );
        assert_eq!(
            press(&ctx, SHIFT, Key::ArrowRight, false),
            vec![UICommand::StepForward10]
        );
        assert_eq!(press(&ctx, CMD, Key::Y, false), vec![UICommand::Redo]);
    }
}
