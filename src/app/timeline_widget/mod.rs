//! The timeline widget (NLA / Sequencer style). It reads the document, mutates only view state
//! ([`TimelineView`]: playhead, selection, zoom, scroll) and its own interaction state, and sends every
//! document change as an [`AppCommand`]: drags as gesture updates carrying their *total* delta, so one
//! drag is one undo step and clamping never drifts.
//!
//! Every clip and lane is an accesskit node with a label ("text clip: a person walks", "legs lane"),
//! which is how the UI tests find them.
//!
//! [`TimelineWidget::show`] lays out one frame (`layout`) and then draws and handles, in this
//! order: the lanes (`lanes`) with their clips (`clips`), the header corner, the ruler, the
//! overlays and the scrollbar (`layout`). Context menus are in `menus`.

use std::sync::mpsc::Sender;

use eframe::egui::{Color32, Id, Key, Painter, Pos2, Rect, Sense, Ui, Vec2, Visuals};

use super::commands::{AppCommand, UICommand};
use super::library::{style_name, StyleDrag, StyleLibrary};
use crate::timeline::{
    BodyPart, ClipId, ClipRef, Edit, LaneId, SnapSettings, Timeline, TimelineView,
};

mod clips;
mod lanes;
mod layout;
mod menus;

use layout::{Layout, Mapping};

pub const HEADER_WIDTH: f32 = 176.0;
pub const RULER_HEIGHT: f32 = 26.0;
pub const LANE_HEIGHT: f32 = 30.0;
pub const SCROLLBAR_HEIGHT: f32 = 12.0;
/// Grab width of a clip edge, in points.
const EDGE: f32 = 6.0;
/// Snap radius in points, converted to frames with the zoom.
const SNAP_PIXELS: f32 = 8.0;
/// Length of a clip added by double-click or drop.
pub const NEW_TEXT_FRAMES: i64 = 60;
pub const NEW_STYLE_FRAMES: i64 = 120;
pub const MIN_PPF: f32 = 0.05;
pub const MAX_PPF: f32 = 40.0;

/// Lane colours: text, whole-body style, then each body part in the viewport's colour for that part
/// (`viewport::Palette`), darkened so a clip's white label stays readable: a glance tells which part a
/// clip drives, and the same part is the same colour on the figure.
pub fn lane_color(lane: LaneId) -> Color32 {
    match lane {
        LaneId::Text(_) => Color32::from_rgb(66, 120, 178),
        LaneId::Style => Color32::from_rgb(176, 112, 60),
        LaneId::Part(part) => crate::viewport::Palette::default()
            .color(part)
            .gamma_multiply(0.72),
    }
}

/// Header name of a lane.
pub fn lane_title(doc: &Timeline, lane: LaneId) -> String {
    match lane {
        LaneId::Text(i) => doc
            .text_tracks()
            .get(i)
            .map_or_else(|| format!("Text {i}"), |t| t.name.clone()),
        LaneId::Style => "Style (whole body)".into(),
        LaneId::Part(p) => match p {
            BodyPart::Legs => "Legs".into(),
            BodyPart::Spine => "Spine".into(),
            BodyPart::LeftArm => "Left arm".into(),
            BodyPart::RightArm => "Right arm".into(),
            BodyPart::Root => "Root".into(),
        },
    }
}

/// What a clip shows: its prompt, or its reference's stem and strength.
pub fn clip_label(clip: &ClipRef<'_>) -> String {
    match clip {
        ClipRef::Text(c) => c.prompt.clone(),
        ClipRef::Style(c) => format!("{} ×{:.2}", style_name(&c.reference), c.strength),
    }
}

/// The accessibility label of a clip (what tests query).
pub fn clip_access_label(lane: LaneId, clip: &ClipRef<'_>) -> String {
    match clip {
        ClipRef::Text(c) => format!("text clip: {}", c.prompt),
        ClipRef::Style(_) => format!("style clip on {lane}: {}", clip_label(clip)),
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum DragKind {
    Move,
    ResizeStart,
    ResizeEnd,
    Loop {
        anchor: u32,
    },
    /// A clip's blend length, from its grip.
    Blend,
    Pan,
    Scrollbar,
}

#[derive(Clone, Debug)]
struct DragOp {
    kind: DragKind,
    ids: Vec<ClipId>,
    /// Pointer frame (fractional) where the press happened.
    origin: f32,
    /// Edges of the dragged clips at drag start (what a move snaps).
    edges: Vec<u32>,
    /// Snap targets at drag start, without the dragged clips' own edges.
    targets: Vec<u32>,
    /// The dragged edge's frame at drag start (resizes).
    edge: u32,
    scroll_at_start: f32,
}

/// The prompt being typed in place on a text clip.
#[derive(Clone, Debug, PartialEq)]
pub struct InlineEdit {
    pub id: ClipId,
    pub text: String,
    focused_once: bool,
}

impl InlineEdit {
    pub fn new(id: ClipId, text: String) -> Self {
        InlineEdit {
            id,
            text,
            focused_once: false,
        }
    }
}

/// Interaction state of the widget that is neither document nor view (kept by the app).
#[derive(Debug, Default)]
pub struct TimelineWidget {
    /// How the ruler and the playhead readout count time.
    pub unit: TimeUnit,
    pub editing: Option<InlineEdit>,
    drag: Option<DragOp>,
    /// Selection anchor for shift-click (the last clicked clip).
    anchor: Option<ClipId>,
    /// Style lanes as laid out in the last frame, for files dropped from outside egui.
    file_targets: Vec<(Rect, LaneId, Mapping)>,
}

/// Clips that need the user's attention, as the app found them.
pub struct ClipMarks<'a> {
    /// Style clips' files that are missing (resolved paths).
    pub missing_files: &'a std::collections::HashSet<std::path::PathBuf>,
    /// Text clips whose prompt is outside what the model was trained on.
    pub unknown_prompts: std::collections::HashSet<ClipId>,
}

/// What the parts of one frame of the widget share: the document and where commands go, the
/// layout, and the painter.
struct Ctx<'a> {
    doc: &'a Timeline,
    library: &'a StyleLibrary,
    /// Clips drawn as needing attention.
    marks: &'a ClipMarks<'a>,
    tx: &'a Sender<AppCommand>,
    /// Base of every egui id of the widget (`id.with(...)`).
    id: Id,
    fps: u32,
    frames: u32,
    lay: Layout,
    snap: SnapSettings,
    visuals: Visuals,
    /// Paints anywhere in the widget.
    painter: Painter,
}

/// How time is counted on the ruler: frames, seconds, or SMPTE-style timecode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeUnit {
    #[default]
    Frames,
    Seconds,
    Timecode,
}

impl TimeUnit {
    pub fn next(self) -> Self {
        match self {
            TimeUnit::Frames => TimeUnit::Seconds,
            TimeUnit::Seconds => TimeUnit::Timecode,
            TimeUnit::Timecode => TimeUnit::Frames,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            TimeUnit::Frames => "frames",
            TimeUnit::Seconds => "seconds",
            TimeUnit::Timecode => "timecode",
        }
    }
}

/// A frame label: "120", "4.0 s", or SMPTE-style timecode "00:00:04:00" (hours, minutes, seconds,
/// frames).
pub fn format_frame(frame: u32, fps: u32, unit: TimeUnit) -> String {
    let fps = fps.max(1);
    match unit {
        TimeUnit::Frames => format!("{frame}"),
        TimeUnit::Seconds => format!("{:.1} s", frame as f32 / fps as f32),
        TimeUnit::Timecode => {
            let (secs, ff) = (frame / fps, frame % fps);
            let (h, m, s) = (secs / 3600, secs / 60 % 60, secs % 60);
            format!("{h:02}:{m:02}:{s:02}:{ff:02}")
        }
    }
}

/// A frame typed in `unit`, as [`format_frame`] writes it: `130`, `4.3 s` (or `4.3`), `00:00:04:10`
/// (shorter timecodes count from the right: `4:10` is 4 s 10 f). A bare number in the timecode unit
/// is frames. `None` for anything else.
pub fn parse_frame(text: &str, fps: u32, unit: TimeUnit) -> Option<f64> {
    let t = text.trim();
    let fps = f64::from(fps.max(1));
    let frames = match unit {
        TimeUnit::Frames => t.trim_end_matches('f').trim().parse::<f64>().ok()?,
        TimeUnit::Seconds => t.trim_end_matches('s').trim().parse::<f64>().ok()? * fps,
        TimeUnit::Timecode if !t.contains(':') => t.parse::<f64>().ok()?,
        TimeUnit::Timecode => {
            let parts: Vec<u32> = t
                .split(':')
                .map(|p| p.trim().parse::<u32>().ok())
                .collect::<Option<_>>()?;
            if parts.len() > 4 {
                return None;
            }
            let (ff, rest) = parts.split_last()?;
            let secs = rest.iter().fold(0u64, |acc, &v| acc * 60 + u64::from(v));
            secs as f64 * fps + f64::from(*ff)
        }
    };
    frames.is_finite().then_some(frames.round())
}

fn send(tx: &Sender<AppCommand>, c: AppCommand) {
    // The receiver lives as long as the app; a send can only fail while it shuts down.
    let _ = tx.send(c);
}

impl TimelineWidget {
    /// The style lane and frame under `pos` in the last frame's layout (where a file dropped from
    /// the file manager lands), if any.
    pub fn file_drop_target(&self, pos: Pos2) -> Option<(LaneId, i64)> {
        self.file_targets
            .iter()
            .find(|(r, _, _)| r.contains(pos))
            .map(|(_, lane, map)| (*lane, map.frame(pos.x).round().max(0.0) as i64))
    }

    /// Height the widget wants for `doc`.
    pub fn desired_height(doc: &Timeline) -> f32 {
        RULER_HEIGHT + LANE_HEIGHT * doc.lanes().len() as f32 + SCROLLBAR_HEIGHT + 4.0
    }

    /// Zoom so the whole timeline fits `width` points of lanes.
    pub fn fit(view: &mut TimelineView, doc: &Timeline, width: f32) {
        let w = (width - HEADER_WIDTH - 20.0).max(50.0);
        view.pixels_per_frame = (w / doc.frames().max(1) as f32).clamp(MIN_PPF, MAX_PPF);
        view.scroll_frame = 0.0;
    }

    pub fn show(
        &mut self,
        ui: &mut Ui,
        doc: &Timeline,
        view: &mut TimelineView,
        library: &StyleLibrary,
        marks: &ClipMarks<'_>,
        tx: &Sender<AppCommand>,
    ) {
        let lanes = doc.lanes();
        let size = Vec2::new(ui.available_width(), ui.available_height().max(80.0));
        let (rect, _) = ui.allocate_exact_size(size, Sense::hover());
        let id = ui.scope_id().with("timeline");
        let fps = doc.fps();
        let frames = doc.frames();
        let lay = Layout::new(ui, rect, lanes.len(), frames, view);
        let snap = SnapSettings {
            threshold: ((SNAP_PIXELS / view.pixels_per_frame).round() as u32).max(1),
            ..view.snap
        };
        let visuals = ui.visuals().clone();
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, visuals.extreme_bg_color);
        let cx = Ctx {
            doc,
            library,
            marks,
            tx,
            id,
            fps,
            frames,
            lay,
            snap,
            visuals,
            painter,
        };

        self.show_lanes(ui, &cx, view, &lanes);
        self.ruler_unit_toggle(ui, &cx);
        self.ruler(ui, &cx, view);
        self.end_marker(ui, &cx);
        layout::paint_ticks(&cx, view, self.unit);
        layout::paint_overlays(&cx, view);
        self.scrollbar(ui, &cx, view);
        self.cancel_drag_on_escape(ui, view, tx);
    }

    /// Escape abandons a drag (the document goes back to where the drag started).
    fn cancel_drag_on_escape(&mut self, ui: &Ui, view: &mut TimelineView, tx: &Sender<AppCommand>) {
        if let Some(d) = &self.drag {
            if ui.input(|i| i.key_pressed(Key::Escape)) {
                if matches!(
                    d.kind,
                    DragKind::Move
                        | DragKind::ResizeStart
                        | DragKind::ResizeEnd
                        | DragKind::Loop { .. }
                        | DragKind::Blend
                ) {
                    send(tx, AppCommand::GestureCancel);
                }
                if d.kind == DragKind::Pan {
                    view.scroll_frame = d.scroll_at_start;
                }
                self.drag = None;
            }
        }
    }
}
