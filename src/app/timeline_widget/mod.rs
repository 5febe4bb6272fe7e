//! The timeline widget (NLA / Sequencer style). It reads the document, mutates only view state
//! ([`TimelineView`]: playhead, selection, zoom, scroll) and its own interaction state, and sends every
//! document change as an [`AppCommand`]: drags as gesture updates carrying their *total* delta, so one
//! drag is one undo step and clamping never drifts.
//!
//! Every clip and lane is an accesskit node with a label ("text clip: a person walks", "legs lane"),
//! which is how the UI tests find them.

use std::sync::mpsc::Sender;

use eframe::egui::{
    self, Align2, Color32, CornerRadius, CursorIcon, FontId, Id, Key, Pos2, Rect, Role, Sense,
    Stroke, StrokeKind, Ui, Vec2, WidgetInfo,
};

use super::commands::{AppCommand, UICommand};
use super::library::{style_name, StyleDrag, StyleLibrary};
use crate::timeline::{BodyPart, ClipId, ClipRef, Edit, LaneId, Timeline, TimelineView};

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

/// Lane colours: text, whole-body style, then one per body part, so a glance tells which part a clip
/// drives.
pub fn lane_color(lane: LaneId) -> Color32 {
    match lane {
        LaneId::Text(_) => Color32::from_rgb(66, 120, 178),
        LaneId::Style => Color32::from_rgb(196, 124, 56),
        LaneId::Part(BodyPart::Legs) => Color32::from_rgb(84, 160, 84),
        LaneId::Part(BodyPart::Spine) => Color32::from_rgb(140, 104, 196),
        LaneId::Part(BodyPart::LeftArm) => Color32::from_rgb(190, 164, 52),
        LaneId::Part(BodyPart::RightArm) => Color32::from_rgb(196, 84, 108),
        LaneId::Part(BodyPart::Root) => Color32::from_rgb(60, 160, 160),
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
    Loop { anchor: u32 },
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
    /// Ruler in seconds instead of frames.
    pub show_seconds: bool,
    pub editing: Option<InlineEdit>,
    drag: Option<DragOp>,
    /// Selection anchor for shift-click (the last clicked clip).
    anchor: Option<ClipId>,
    /// Style lanes as laid out in the last frame, for files dropped from outside egui.
    file_targets: Vec<(Rect, LaneId, Mapping)>,
}

/// Pixel ↔ frame mapping of one frame of the widget.
#[derive(Clone, Copy, Debug)]
struct Mapping {
    left: f32,
    ppf: f32,
    scroll: f32,
}

impl Mapping {
    fn x(&self, frame: f32) -> f32 {
        self.left + (frame - self.scroll) * self.ppf
    }
    fn frame(&self, x: f32) -> f32 {
        (x - self.left) / self.ppf + self.scroll
    }
}

/// A frame label: "120" or "4.0 s".
pub fn format_frame(frame: u32, fps: u32, seconds: bool) -> String {
    if seconds {
        format!("{:.1} s", frame as f32 / fps.max(1) as f32)
    } else {
        format!("{frame}")
    }
}

/// Ruler tick spacing in frames: the smallest "nice" step at least `min_px` apart.
fn tick_step(ppf: f32, fps: u32, seconds: bool) -> u32 {
    let fps = fps.max(1);
    let nice: &[u32] = if seconds {
        &[1, 2, 5, 10, 30, 60]
    } else {
        &[1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]
    };
    let unit = if seconds { fps } else { 1 };
    let steps = if seconds {
        // Sub-second steps first (in frames), then whole seconds.
        [3u32, 6, 15]
            .iter()
            .copied()
            .chain(nice.iter().map(|s| s * unit))
            .collect::<Vec<_>>()
    } else {
        nice.to_vec()
    };
    steps
        .into_iter()
        .find(|&s| s as f32 * ppf >= 64.0)
        .unwrap_or(600 * unit)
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
        tx: &Sender<AppCommand>,
    ) {
        let lanes = doc.lanes();
        let size = Vec2::new(ui.available_width(), ui.available_height().max(80.0));
        let (rect, _) = ui.allocate_exact_size(size, Sense::hover());
        let id = ui.scope_id().with("timeline");
        let fps = doc.fps();
        let frames = doc.frames();

        let lanes_left = rect.left() + HEADER_WIDTH;
        let ruler = Rect::from_min_max(
            Pos2::new(lanes_left, rect.top()),
            Pos2::new(rect.right(), rect.top() + RULER_HEIGHT),
        );
        let lanes_bottom = (rect.top() + RULER_HEIGHT + LANE_HEIGHT * lanes.len() as f32)
            .min(rect.bottom() - SCROLLBAR_HEIGHT);
        let lanes_rect = Rect::from_min_max(
            Pos2::new(lanes_left, ruler.bottom()),
            Pos2::new(rect.right(), lanes_bottom),
        );
        let scrollbar = Rect::from_min_max(
            Pos2::new(lanes_left, lanes_bottom + 2.0),
            Pos2::new(rect.right(), lanes_bottom + 2.0 + SCROLLBAR_HEIGHT - 2.0),
        );
        let visible_frames = (ruler.width() / view.pixels_per_frame).max(1.0);

        // Zoom (ctrl+wheel, around the pointer) and pan (wheel), before anything reads the mapping.
        let time_area = ruler.union(lanes_rect).union(scrollbar);
        if let Some(pos) = ui
            .ctx()
            .pointer_hover_pos()
            .filter(|p| time_area.contains(*p))
        {
            let (zoom, scroll) = ui.input(|i| (i.zoom_delta(), i.smooth_scroll_delta));
            if zoom != 1.0 {
                let m = Mapping {
                    left: lanes_left,
                    ppf: view.pixels_per_frame,
                    scroll: view.scroll_frame,
                };
                let f = m.frame(pos.x);
                view.pixels_per_frame = (view.pixels_per_frame * zoom).clamp(MIN_PPF, MAX_PPF);
                view.scroll_frame = f - (pos.x - lanes_left) / view.pixels_per_frame;
            } else if scroll != Vec2::ZERO {
                view.scroll_frame -= (scroll.x + scroll.y) / view.pixels_per_frame;
            }
        }
        let visible_frames = visible_frames.min(ruler.width() / view.pixels_per_frame);
        let margin = 20.0 / view.pixels_per_frame;
        view.scroll_frame = view.scroll_frame.clamp(
            -margin,
            (frames as f32 - visible_frames + margin).max(-margin),
        );
        let map = Mapping {
            left: lanes_left,
            ppf: view.pixels_per_frame,
            scroll: view.scroll_frame,
        };
        let snap = crate::timeline::SnapSettings {
            enabled: view.snap.enabled,
            threshold: ((SNAP_PIXELS / view.pixels_per_frame).round() as u32).max(1),
        };
        let pointer_frame = |ui: &Ui| {
            ui.input(|i| i.pointer.interact_pos())
                .map(|p| map.frame(p.x))
        };

        let visuals = ui.visuals().clone();
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, visuals.extreme_bg_color);

        // ---- lanes: background, headers, clips ----
        let mut open_menu_for_lane = None;
        self.file_targets.clear();
        let files_hovering = ui.input(|i| !i.raw.hovered_files.is_empty());
        for (row, &lane) in lanes.iter().enumerate() {
            let top = ruler.bottom() + row as f32 * LANE_HEIGHT;
            let lane_rect = Rect::from_min_max(
                Pos2::new(lanes_left, top),
                Pos2::new(rect.right(), top + LANE_HEIGHT),
            );
            if lane_rect.top() >= lanes_bottom {
                break;
            }
            let (muted, solo) = doc.lane_flags(lane).unwrap_or((false, false));
            let stripe = if row % 2 == 0 {
                visuals.faint_bg_color
            } else {
                visuals.extreme_bg_color
            };
            painter.rect_filled(lane_rect, 0.0, stripe);

            // Lane background: double-click adds, right-click menu, drop target, middle-drag pans.
            let bg = ui.interact(lane_rect, id.with(("lane", row)), Sense::click_and_drag());
            bg.widget_info(|| WidgetInfo::labeled(Role::Group, true, lane.to_string()));
            let bg_frame = bg
                .interact_pointer_pos()
                .or(bg.hover_pos())
                .map(|p| map.frame(p.x).round() as i64);
            if bg.double_clicked() {
                if let Some(f) = bg_frame {
                    let f = snap.snap(f, &doc.snap_targets(&[], Some(view.playhead)));
                    match lane {
                        LaneId::Text(track) => send(
                            tx,
                            AppCommand::AddTextClipAndEdit {
                                track,
                                start: f,
                                end: f + NEW_TEXT_FRAMES,
                            },
                        ),
                        _ => {
                            if let Some(e) = library.default_reference() {
                                send(
                                    tx,
                                    AppCommand::Edit(Edit::AddStyleClip {
                                        lane,
                                        start: f,
                                        end: f + NEW_STYLE_FRAMES,
                                        reference: e.path.clone(),
                                        strength: 1.0,
                                    }),
                                );
                            }
                        }
                    }
                }
            } else if bg.clicked() && !ui.input(|i| i.modifiers.command || i.modifiers.shift) {
                view.selection.clear();
                self.commit_inline(tx);
            }
            if bg.drag_started_by(egui::PointerButton::Middle) {
                self.drag = Some(DragOp {
                    kind: DragKind::Pan,
                    ids: vec![],
                    origin: 0.0,
                    edges: vec![],
                    targets: vec![],
                    edge: 0,
                    scroll_at_start: view.scroll_frame,
                });
            }
            if bg.dragged_by(egui::PointerButton::Middle) {
                view.scroll_frame -= bg.drag_delta().x / view.pixels_per_frame;
            }
            if bg.drag_stopped()
                && matches!(self.drag.as_ref().map(|d| d.kind), Some(DragKind::Pan))
            {
                self.drag = None;
            }
            if !lane.is_text() {
                self.file_targets.push((lane_rect, lane, map));
                if bg.dnd_hover_payload::<StyleDrag>().is_some() || (files_hovering && bg.hovered())
                {
                    painter.rect_stroke(
                        lane_rect.shrink(1.0),
                        3.0,
                        Stroke::new(2.0, lane_color(lane)),
                        StrokeKind::Inside,
                    );
                }
                if let (Some(p), Some(f)) = (bg.dnd_release_payload::<StyleDrag>(), bg_frame) {
                    let f = snap.snap(f, &doc.snap_targets(&[], Some(view.playhead)));
                    send(
                        tx,
                        AppCommand::Edit(Edit::AddStyleClip {
                            lane,
                            start: f,
                            end: f + NEW_STYLE_FRAMES,
                            reference: p.path.clone(),
                            strength: 1.0,
                        }),
                    );
                }
            }
            bg.context_menu(|ui| {
                open_menu_for_lane = Some(lane);
                self.lane_menu(ui, doc, view, library, lane, bg_frame.unwrap_or(0), tx);
            });

            // Clips.
            let color = lane_color(lane);
            for clip in doc.lane_clips(lane) {
                let x0 = map.x(clip.start() as f32);
                let x1 = map.x(clip.end() as f32);
                if x1 < lanes_left || x0 > rect.right() {
                    continue;
                }
                let crect = Rect::from_min_max(
                    Pos2::new(x0, lane_rect.top() + 3.0),
                    Pos2::new(x1, lane_rect.bottom() - 3.0),
                );
                let cid = id.with(("clip", clip.id()));
                let resp = ui.interact(crect.intersect(lanes_rect), cid, Sense::click_and_drag());
                let access = clip_access_label(lane, &clip);
                resp.widget_info(|| WidgetInfo::labeled(Role::Button, true, &access));
                let selected = view.selection.contains(&clip.id());

                // Which part is under the pointer: an edge resizes, the body moves.
                let edge = (crect.width() / 4.0).min(EDGE);
                let zone = |p: Pos2| {
                    if p.x <= crect.left() + edge {
                        DragKind::ResizeStart
                    } else if p.x >= crect.right() - edge {
                        DragKind::ResizeEnd
                    } else {
                        DragKind::Move
                    }
                };
                if let Some(p) = resp.hover_pos() {
                    let icon = match zone(p) {
                        DragKind::Move => CursorIcon::Grab,
                        _ => CursorIcon::ResizeHorizontal,
                    };
                    ui.ctx().set_cursor_icon(icon);
                }

                if resp.clicked() || resp.secondary_clicked() || resp.drag_started() {
                    let m = ui.input(|i| i.modifiers);
                    let is_drag = resp.drag_started();
                    if resp.secondary_clicked() || is_drag {
                        if !selected {
                            if !(m.command || m.shift) {
                                view.selection.clear();
                            }
                            view.selection.insert(clip.id());
                        }
                    } else if m.command {
                        if !view.selection.remove(&clip.id()) {
                            view.selection.insert(clip.id());
                        }
                    } else if m.shift {
                        self.select_range(doc, view, lane, clip.id());
                    } else {
                        view.selection.clear();
                        view.selection.insert(clip.id());
                    }
                    if !m.shift {
                        self.anchor = Some(clip.id());
                    }
                }
                if resp.drag_started_by(egui::PointerButton::Primary) {
                    let press = ui
                        .input(|i| i.pointer.press_origin())
                        .or(resp.interact_pointer_pos())
                        .unwrap_or(crect.center());
                    let kind = zone(press);
                    let ids: Vec<ClipId> = if kind == DragKind::Move {
                        view.selected()
                    } else {
                        vec![clip.id()]
                    };
                    let edge = match kind {
                        DragKind::ResizeStart => clip.start(),
                        _ => clip.end(),
                    };
                    self.drag = Some(DragOp {
                        kind,
                        edges: doc.clip_edges(&ids),
                        targets: doc.snap_targets(&ids, Some(view.playhead)),
                        ids,
                        origin: map.frame(press.x),
                        edge,
                        scroll_at_start: view.scroll_frame,
                    });
                }
                if resp.dragged_by(egui::PointerButton::Primary) || resp.drag_stopped() {
                    if let (Some(d), Some(f)) = (self.drag.as_ref(), pointer_frame(ui)) {
                        let delta = (f - d.origin).round() as i64;
                        let edit = match d.kind {
                            DragKind::Move => Some(Edit::Move {
                                ids: d.ids.clone(),
                                delta: snap.snap_delta(&d.edges, delta, &d.targets),
                            }),
                            DragKind::ResizeStart => Some(Edit::ResizeStart {
                                id: d.ids[0],
                                new: snap.snap(i64::from(d.edge) + delta, &d.targets),
                            }),
                            DragKind::ResizeEnd => Some(Edit::ResizeEnd {
                                id: d.ids[0],
                                new: snap.snap(i64::from(d.edge) + delta, &d.targets),
                            }),
                            _ => None,
                        };
                        if let Some(e) = edit {
                            send(tx, AppCommand::GestureUpdate(e));
                        }
                        if resp.dragged() {
                            ui.ctx().set_cursor_icon(match d.kind {
                                DragKind::Move => CursorIcon::Grabbing,
                                _ => CursorIcon::ResizeHorizontal,
                            });
                        }
                    }
                    if resp.drag_stopped() {
                        self.drag = None;
                        send(tx, AppCommand::GestureEnd);
                    }
                }
                if resp.double_clicked() {
                    if let ClipRef::Text(t) = clip {
                        self.editing = Some(InlineEdit::new(t.id, t.prompt.clone()));
                    }
                }
                if let ClipRef::Style(_) = clip {
                    if let Some(p) = resp.dnd_release_payload::<StyleDrag>() {
                        send(
                            tx,
                            AppCommand::Edit(Edit::SetReference {
                                ids: vec![clip.id()],
                                reference: p.path.clone(),
                            }),
                        );
                    }
                }
                resp.context_menu(|ui| self.clip_menu(ui, doc, view, library, lane, &clip, tx));

                // Paint.
                let mut fill = if muted {
                    color.gamma_multiply(0.35)
                } else {
                    color
                };
                if resp.hovered() {
                    fill = fill.gamma_multiply(1.15);
                }
                let painter = ui.painter_at(lanes_rect);
                painter.rect_filled(crect, CornerRadius::same(5), fill);
                let stroke = if selected {
                    Stroke::new(2.0, Color32::WHITE)
                } else {
                    Stroke::new(1.0, Color32::from_black_alpha(120))
                };
                painter.rect_stroke(crect, CornerRadius::same(5), stroke, StrokeKind::Inside);
                // Edge grips.
                for gx in [crect.left() + 3.0, crect.right() - 3.0] {
                    painter.line_segment(
                        [
                            Pos2::new(gx, crect.top() + 6.0),
                            Pos2::new(gx, crect.bottom() - 6.0),
                        ],
                        Stroke::new(1.0, Color32::from_white_alpha(70)),
                    );
                }
                let editing_this = self.editing.as_ref().is_some_and(|e| e.id == clip.id());
                if !editing_this && crect.width() > 14.0 {
                    let text_rect = crect.shrink2(Vec2::new(7.0, 0.0)).intersect(lanes_rect);
                    painter.with_clip_rect(text_rect).text(
                        Pos2::new(text_rect.left().max(crect.left() + 7.0), crect.center().y),
                        Align2::LEFT_CENTER,
                        clip_label(&clip),
                        FontId::proportional(13.0),
                        Color32::WHITE,
                    );
                }
                if editing_this {
                    self.inline_editor(ui, crect, tx);
                }
            }

            // Header: colour swatch, name, mute / solo.
            let header = Rect::from_min_max(
                Pos2::new(rect.left(), top),
                Pos2::new(lanes_left - 1.0, top + LANE_HEIGHT),
            );
            painter.rect_filled(header, 0.0, visuals.panel_fill);
            painter.rect_filled(
                Rect::from_min_size(
                    header.min + Vec2::new(0.0, 2.0),
                    Vec2::new(4.0, LANE_HEIGHT - 4.0),
                ),
                1.0,
                color,
            );
            painter.text(
                Pos2::new(header.left() + 12.0, header.center().y),
                Align2::LEFT_CENTER,
                lane_title(doc, lane),
                FontId::proportional(13.0),
                if muted {
                    visuals.weak_text_color()
                } else {
                    visuals.text_color()
                },
            );
            let bsize = Vec2::new(22.0, LANE_HEIGHT - 8.0);
            let solo_rect =
                Rect::from_min_size(Pos2::new(header.right() - 4.0 - bsize.x, top + 4.0), bsize);
            let mute_rect = solo_rect.translate(Vec2::new(-bsize.x - 3.0, 0.0));
            let m = ui
                .put(mute_rect, egui::Button::new("M").selected(muted))
                .on_hover_text(format!("Mute the {lane}"));
            if m.clicked() {
                send(
                    tx,
                    AppCommand::Edit(Edit::SetMute {
                        lane,
                        muted: !muted,
                    }),
                );
            }
            let s = ui
                .put(solo_rect, egui::Button::new("S").selected(solo))
                .on_hover_text(format!("Solo the {lane}"));
            if s.clicked() {
                send(tx, AppCommand::Edit(Edit::SetSolo { lane, solo: !solo }));
            }
        }
        let _ = open_menu_for_lane;

        // Header column corner: frames / seconds toggle.
        let corner = Rect::from_min_max(rect.min, Pos2::new(lanes_left - 1.0, ruler.bottom()));
        painter.rect_filled(corner, 0.0, visuals.panel_fill);
        let unit = if self.show_seconds {
            "seconds"
        } else {
            "frames"
        };
        if ui
            .put(
                corner.shrink(3.0),
                egui::Button::new(format!("Ruler: {unit}")).small(),
            )
            .on_hover_text("Show the ruler in frames or seconds")
            .clicked()
        {
            send(tx, AppCommand::Ui(UICommand::ToggleSeconds));
        }

        // ---- ruler: scrub (click/drag), loop region (shift+drag) ----
        let rresp = ui.interact(ruler, id.with("ruler"), Sense::click_and_drag());
        rresp.widget_info(|| WidgetInfo::labeled(Role::Slider, true, "timeline ruler"));
        if rresp.drag_started() && ui.input(|i| i.modifiers.shift) {
            let f = ui
                .input(|i| i.pointer.press_origin())
                .map_or(0.0, |p| map.frame(p.x));
            self.drag = Some(DragOp {
                kind: DragKind::Loop {
                    anchor: f.round().clamp(0.0, frames as f32) as u32,
                },
                ids: vec![],
                origin: f,
                edges: vec![],
                targets: doc.snap_targets(&[], Some(view.playhead)),
                edge: 0,
                scroll_at_start: view.scroll_frame,
            });
        }
        let looping = matches!(
            self.drag.as_ref().map(|d| d.kind),
            Some(DragKind::Loop { .. })
        );
        if looping && (rresp.dragged() || rresp.drag_stopped()) {
            if let (Some(d), Some(f)) = (self.drag.as_ref(), pointer_frame(ui)) {
                if let DragKind::Loop { anchor } = d.kind {
                    let f = snap
                        .snap(f.round() as i64, &d.targets)
                        .clamp(0, i64::from(frames)) as u32;
                    let (a, b) = (anchor.min(f), anchor.max(f));
                    if b > a {
                        send(
                            tx,
                            AppCommand::GestureUpdate(Edit::SetLoop {
                                region: Some((a, b)),
                            }),
                        );
                    }
                }
            }
            if rresp.drag_stopped() {
                self.drag = None;
                send(tx, AppCommand::GestureEnd);
            }
        } else if rresp.is_pointer_button_down_on() || rresp.clicked() {
            if let Some(f) = pointer_frame(ui) {
                view.playhead = (f.round().max(0.0) as u32).min(frames.saturating_sub(1));
            }
        }
        rresp.context_menu(|ui| {
            if ui
                .add_enabled(
                    doc.loop_region().is_some(),
                    egui::Button::new("Clear loop region"),
                )
                .clicked()
            {
                send(tx, AppCommand::Edit(Edit::SetLoop { region: None }));
                ui.close();
            }
            ui.label(egui::RichText::new("Shift+drag in the ruler sets a loop").weak());
        });

        // Ruler ticks.
        painter.rect_filled(ruler, 0.0, visuals.panel_fill);
        let step = tick_step(view.pixels_per_frame, fps, self.show_seconds);
        let first = (map.frame(ruler.left()).max(0.0) as u32 / step) * step;
        let last = map.frame(ruler.right()).min(frames as f32) as u32;
        let mut f = first;
        while f <= last {
            let x = map.x(f as f32);
            painter.line_segment(
                [
                    Pos2::new(x, ruler.bottom() - 8.0),
                    Pos2::new(x, ruler.bottom()),
                ],
                Stroke::new(1.0, visuals.weak_text_color()),
            );
            painter.line_segment(
                [Pos2::new(x, ruler.bottom()), Pos2::new(x, lanes_bottom)],
                Stroke::new(1.0, Color32::from_white_alpha(10)),
            );
            painter.text(
                Pos2::new(x + 3.0, ruler.top() + 3.0),
                Align2::LEFT_TOP,
                format_frame(f, fps, self.show_seconds),
                FontId::proportional(11.0),
                visuals.text_color(),
            );
            f += step;
        }
        // End of the timeline.
        let end_x = map.x(frames as f32);
        if end_x < rect.right() {
            painter.rect_filled(
                Rect::from_min_max(
                    Pos2::new(end_x, ruler.top()),
                    Pos2::new(rect.right(), lanes_bottom),
                ),
                0.0,
                Color32::from_black_alpha(90),
            );
        }
        // Loop region, shaded over ruler and lanes.
        if let Some((s, e)) = doc.loop_region() {
            let r = Rect::from_min_max(
                Pos2::new(map.x(s as f32).max(lanes_left), ruler.top()),
                Pos2::new(map.x(e as f32).min(rect.right()), lanes_bottom),
            );
            if r.width() > 0.0 {
                painter.rect_filled(r, 0.0, Color32::from_rgba_unmultiplied(90, 160, 255, 28));
                painter.rect_filled(
                    Rect::from_min_max(r.min, Pos2::new(r.right(), ruler.top() + 4.0)),
                    0.0,
                    Color32::from_rgb(90, 160, 255),
                );
            }
        }
        // Playhead.
        let px = map.x(view.playhead as f32);
        if px >= lanes_left && px <= rect.right() {
            let red = Color32::from_rgb(230, 70, 60);
            painter.line_segment(
                [Pos2::new(px, ruler.top()), Pos2::new(px, lanes_bottom)],
                Stroke::new(1.5, red),
            );
            painter.add(egui::Shape::convex_polygon(
                vec![
                    Pos2::new(px - 5.0, ruler.bottom() - 9.0),
                    Pos2::new(px + 5.0, ruler.bottom() - 9.0),
                    Pos2::new(px, ruler.bottom()),
                ],
                red,
                Stroke::NONE,
            ));
        }

        // ---- horizontal scrollbar ----
        let total = frames as f32 + 2.0 * margin;
        let visible = (scrollbar.width() / view.pixels_per_frame).min(total);
        let thumb_w = (visible / total * scrollbar.width())
            .max(24.0)
            .min(scrollbar.width());
        let thumb_x = scrollbar.left()
            + ((view.scroll_frame + margin) / total * scrollbar.width())
                .clamp(0.0, scrollbar.width() - thumb_w);
        let thumb = Rect::from_min_size(
            Pos2::new(thumb_x, scrollbar.top()),
            Vec2::new(thumb_w, scrollbar.height()),
        );
        let sresp = ui.interact(scrollbar, id.with("scrollbar"), Sense::click_and_drag());
        sresp.widget_info(|| WidgetInfo::labeled(Role::Group, true, "timeline scrollbar"));
        if sresp.drag_started() {
            self.drag = Some(DragOp {
                kind: DragKind::Scrollbar,
                ids: vec![],
                origin: 0.0,
                edges: vec![],
                targets: vec![],
                edge: 0,
                scroll_at_start: view.scroll_frame,
            });
        }
        if sresp.dragged() {
            view.scroll_frame += sresp.drag_delta().x * total / scrollbar.width();
        }
        if sresp.drag_stopped() {
            self.drag = None;
        }
        painter.rect_filled(scrollbar, 4.0, visuals.faint_bg_color);
        painter.rect_filled(
            thumb,
            4.0,
            if sresp.hovered() || sresp.dragged() {
                visuals.widgets.hovered.bg_fill
            } else {
                visuals.widgets.inactive.bg_fill
            },
        );

        // Escape abandons a drag (the document goes back to where the drag started).
        if let Some(d) = &self.drag {
            if ui.input(|i| i.key_pressed(Key::Escape)) {
                if matches!(
                    d.kind,
                    DragKind::Move
                        | DragKind::ResizeStart
                        | DragKind::ResizeEnd
                        | DragKind::Loop { .. }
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

    /// Shift-click: select every clip of the lane between the anchor and `id`.
    fn select_range(&self, doc: &Timeline, view: &mut TimelineView, lane: LaneId, id: ClipId) {
        let clips = doc.lane_clips(lane);
        let at = |x: ClipId| clips.iter().position(|c| c.id() == x);
        match (self.anchor.and_then(at), at(id)) {
            (Some(a), Some(b)) => {
                for c in &clips[a.min(b)..=a.max(b)] {
                    view.selection.insert(c.id());
                }
            }
            _ => {
                view.selection.insert(id);
            }
        }
    }

    /// The TextEdit overlay on a text clip: Enter (or clicking away) commits, Escape cancels.
    fn inline_editor(&mut self, ui: &mut Ui, crect: Rect, tx: &Sender<AppCommand>) {
        let Some(ed) = self.editing.as_mut() else {
            return;
        };
        let escape = ui.input(|i| i.key_pressed(Key::Escape));
        let rect = Rect::from_min_size(
            crect.min,
            Vec2::new(crect.width().max(220.0), crect.height()),
        );
        let resp = ui.put(
            rect,
            egui::TextEdit::singleline(&mut ed.text)
                .id(Id::unique(("inline prompt", ed.id)))
                .hint_text("describe the action…"),
        );
        if !ed.focused_once {
            resp.request_focus();
            ed.focused_once = true;
        } else if escape {
            self.editing = None;
        } else if resp.lost_focus() {
            self.commit_inline(tx);
        }
    }

    /// Send the typed prompt (if any) and close the editor.
    pub fn commit_inline(&mut self, tx: &Sender<AppCommand>) {
        if let Some(ed) = self.editing.take() {
            send(
                tx,
                AppCommand::Edit(Edit::SetPrompt {
                    id: ed.id,
                    prompt: ed.text.trim().to_string(),
                }),
            );
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn lane_menu(
        &mut self,
        ui: &mut Ui,
        doc: &Timeline,
        view: &TimelineView,
        library: &StyleLibrary,
        lane: LaneId,
        frame: i64,
        tx: &Sender<AppCommand>,
    ) {
        let (muted, solo) = doc.lane_flags(lane).unwrap_or((false, false));
        match lane {
            LaneId::Text(track) => {
                if ui.button("Add text clip here").clicked() {
                    send(
                        tx,
                        AppCommand::AddTextClipAndEdit {
                            track,
                            start: frame,
                            end: frame + NEW_TEXT_FRAMES,
                        },
                    );
                    ui.close();
                }
            }
            _ => {
                ui.menu_button("Add style clip here", |ui| {
                    if library.usable().next().is_none() {
                        ui.label("the library has no usable clips yet");
                    }
                    for e in library.usable() {
                        if ui.button(&e.name).clicked() {
                            send(
                                tx,
                                AppCommand::Edit(Edit::AddStyleClip {
                                    lane,
                                    start: frame,
                                    end: frame + NEW_STYLE_FRAMES,
                                    reference: e.path.clone(),
                                    strength: 1.0,
                                }),
                            );
                            ui.close();
                        }
                    }
                });
            }
        }
        if ui.button("Split at playhead").clicked() {
            send(
                tx,
                AppCommand::Edit(Edit::SplitAt {
                    ids: None,
                    frame: view.playhead,
                }),
            );
            ui.close();
        }
        ui.separator();
        mute_lane_entry(ui, lane, muted, tx);
        if ui
            .button(if solo { "Unsolo lane" } else { "Solo lane" })
            .clicked()
        {
            send(tx, AppCommand::Edit(Edit::SetSolo { lane, solo: !solo }));
            ui.close();
        }
        if lane.is_text() {
            ui.separator();
            if ui.button("Add text track").clicked() {
                let name = format!("Text {}", doc.text_tracks().len() + 1);
                send(tx, AppCommand::Edit(Edit::AddTextTrack { name }));
                ui.close();
            }
            if let LaneId::Text(index) = lane {
                if ui
                    .add_enabled(
                        doc.text_tracks().len() > 1,
                        egui::Button::new("Remove this track"),
                    )
                    .clicked()
                {
                    send(tx, AppCommand::Edit(Edit::RemoveTextTrack { index }));
                    ui.close();
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn clip_menu(
        &mut self,
        ui: &mut Ui,
        doc: &Timeline,
        view: &TimelineView,
        library: &StyleLibrary,
        lane: LaneId,
        clip: &ClipRef<'_>,
        tx: &Sender<AppCommand>,
    ) {
        let ids: Vec<ClipId> = if view.selection.contains(&clip.id()) {
            view.selected()
        } else {
            vec![clip.id()]
        };
        let ph = view.playhead;
        let can_split = ph >= clip.start() + crate::timeline::MIN_CLIP_FRAMES
            && ph + crate::timeline::MIN_CLIP_FRAMES <= clip.end();
        if let ClipRef::Text(t) = clip {
            if ui.button("Edit prompt").clicked() {
                self.editing = Some(InlineEdit::new(t.id, t.prompt.clone()));
                ui.close();
            }
        }
        if ui
            .add_enabled(can_split, egui::Button::new("Split at playhead"))
            .clicked()
        {
            send(
                tx,
                AppCommand::Edit(Edit::SplitAt {
                    ids: Some(vec![clip.id()]),
                    frame: ph,
                }),
            );
            ui.close();
        }
        if ui.button("Duplicate").clicked() {
            send(tx, AppCommand::Edit(Edit::Duplicate { ids: ids.clone() }));
            ui.close();
        }
        if ui.button("Delete").clicked() {
            send(tx, AppCommand::Edit(Edit::Delete { ids: ids.clone() }));
            ui.close();
        }
        if let ClipRef::Style(s) = clip {
            ui.separator();
            ui.menu_button("Set style reference", |ui| {
                for e in library.usable() {
                    let current = doc.resolve_reference(&s.reference) == e.path;
                    if ui
                        .add(egui::Button::new(&e.name).selected(current))
                        .clicked()
                    {
                        send(
                            tx,
                            AppCommand::Edit(Edit::SetReference {
                                ids: vec![clip.id()],
                                reference: e.path.clone(),
                            }),
                        );
                        ui.close();
                    }
                }
            });
            ui.menu_button("Move to lane", |ui| {
                for target in doc
                    .lanes()
                    .into_iter()
                    .filter(|l| !l.is_text() && *l != lane)
                {
                    if ui.button(lane_title(doc, target)).clicked() {
                        send(
                            tx,
                            AppCommand::Edit(Edit::MoveToLane {
                                ids: vec![clip.id()],
                                lane: target,
                            }),
                        );
                        ui.close();
                    }
                }
            });
        }
        ui.separator();
        let (muted, _) = doc.lane_flags(lane).unwrap_or((false, false));
        mute_lane_entry(ui, lane, muted, tx);
    }
}

/// The "Mute lane" / "Unmute lane" entry of the lane and clip context menus.
fn mute_lane_entry(ui: &mut egui::Ui, lane: LaneId, muted: bool, tx: &Sender<AppCommand>) {
    if ui
        .button(if muted { "Unmute lane" } else { "Mute lane" })
        .clicked()
    {
        send(
            tx,
            AppCommand::Edit(Edit::SetMute {
                lane,
                muted: !muted,
            }),
        );
        ui.close();
    }
}
