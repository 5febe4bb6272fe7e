//! The lanes: each one's background (double-click adds a clip, right-click menu, drop target,
//! middle-drag pans), its clips, and its header (colour swatch, name, mute / solo).

use eframe::egui::{
    self, Align2, Color32, FontId, Pos2, Rect, Role, Sense, Stroke, StrokeKind, Ui, Vec2,
    WidgetInfo,
};

use super::{
    lane_color, lane_title, send, AppCommand, Ctx, DragKind, DragOp, Edit, LaneId, StyleDrag,
    TimelineView, TimelineWidget, LANE_HEIGHT, NEW_STYLE_FRAMES, NEW_TEXT_FRAMES,
};

/// One lane as laid out in this frame.
pub(super) struct Row {
    /// Position from the top (for the egui id and the stripes).
    pub(super) index: usize,
    pub(super) lane: LaneId,
    /// The lane's part of the time area (right of the header).
    pub(super) rect: Rect,
    pub(super) muted: bool,
    pub(super) solo: bool,
    pub(super) color: Color32,
}

impl TimelineWidget {
    /// Every lane that fits: background, clips, header.
    pub(super) fn show_lanes(
        &mut self,
        ui: &mut Ui,
        cx: &Ctx,
        view: &mut TimelineView,
        lanes: &[LaneId],
    ) {
        let lay = &cx.lay;
        self.file_targets.clear();
        let files_hovering = ui.input(|i| !i.raw.hovered_files.is_empty());
        for (index, &lane) in lanes.iter().enumerate() {
            let top = lay.ruler.bottom() + index as f32 * LANE_HEIGHT;
            let rect = Rect::from_min_max(
                Pos2::new(lay.lanes_left, top),
                Pos2::new(lay.rect.right(), top + LANE_HEIGHT),
            );
            if rect.top() >= lay.lanes_bottom {
                break;
            }
            let (muted, solo) = cx.doc.lane_flags(lane).unwrap_or((false, false));
            let row = Row {
                index,
                lane,
                rect,
                muted,
                solo,
                color: lane_color(lane),
            };
            self.lane_background(ui, cx, view, &row, files_hovering);
            for clip in cx.doc.lane_clips(lane) {
                self.show_clip(ui, cx, view, &row, clip);
            }
            self.lane_header(ui, cx, &row);
        }
    }

    /// Lane background: double-click adds, right-click menu, drop target, middle-drag pans.
    fn lane_background(
        &mut self,
        ui: &mut Ui,
        cx: &Ctx,
        view: &mut TimelineView,
        row: &Row,
        files_hovering: bool,
    ) {
        let (lane, lane_rect, map) = (row.lane, row.rect, cx.lay.map);
        let stripe = if row.index.is_multiple_of(2) {
            cx.visuals.faint_bg_color
        } else {
            cx.visuals.extreme_bg_color
        };
        cx.painter.rect_filled(lane_rect, 0.0, stripe);

        let bg = ui.interact(
            lane_rect,
            cx.id.with(("lane", row.index)),
            Sense::click_and_drag(),
        );
        bg.widget_info(|| WidgetInfo::labeled(Role::Group, true, lane.to_string()));
        let bg_frame = bg
            .interact_pointer_pos()
            .or(bg.hover_pos())
            .map(|p| map.frame(p.x).round() as i64);
        if bg.double_clicked() {
            if let Some(f) = bg_frame {
                add_clip_at(cx, view, lane, f);
            }
        } else if bg.clicked() && !ui.input(|i| i.modifiers.command || i.modifiers.shift) {
            view.selection.clear();
            self.commit_inline(cx.tx);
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
        if bg.drag_stopped() && matches!(self.drag.as_ref().map(|d| d.kind), Some(DragKind::Pan)) {
            self.drag = None;
        }
        if !lane.is_text() {
            self.file_targets.push((lane_rect, lane, map));
            if bg.dnd_hover_payload::<StyleDrag>().is_some() || (files_hovering && bg.hovered()) {
                cx.painter.rect_stroke(
                    lane_rect.shrink(1.0),
                    3.0,
                    Stroke::new(2.0, lane_color(lane)),
                    StrokeKind::Inside,
                );
            }
            if let (Some(p), Some(f)) = (bg.dnd_release_payload::<StyleDrag>(), bg_frame) {
                let f = cx
                    .snap
                    .snap(f, &cx.doc.snap_targets(&[], Some(view.playhead)));
                send(
                    cx.tx,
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
            self.lane_menu(ui, cx, view, lane, bg_frame.unwrap_or(0));
        });
    }

    /// Header: colour swatch, name, mute / solo.
    fn lane_header(&self, ui: &mut Ui, cx: &Ctx, row: &Row) {
        let (lane, top, painter, visuals) = (row.lane, row.rect.top(), &cx.painter, &cx.visuals);
        let header = Rect::from_min_max(
            Pos2::new(cx.lay.rect.left(), top),
            Pos2::new(cx.lay.lanes_left - 1.0, top + LANE_HEIGHT),
        );
        painter.rect_filled(header, 0.0, visuals.panel_fill);
        painter.rect_filled(
            Rect::from_min_size(
                header.min + Vec2::new(0.0, 2.0),
                Vec2::new(4.0, LANE_HEIGHT - 4.0),
            ),
            1.0,
            row.color,
        );
        painter.text(
            Pos2::new(header.left() + 12.0, header.center().y),
            Align2::LEFT_CENTER,
            lane_title(cx.doc, lane),
            FontId::proportional(13.0),
            if row.muted {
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
            .put(mute_rect, egui::Button::new("M").selected(row.muted))
            .on_hover_text(format!("Mute the {lane}"));
        if m.clicked() {
            send(
                cx.tx,
                AppCommand::Edit(Edit::SetMute {
                    lane,
                    muted: !row.muted,
                }),
            );
        }
        let s = ui
            .put(solo_rect, egui::Button::new("S").selected(row.solo))
            .on_hover_text(format!("Solo the {lane}"));
        if s.clicked() {
            send(
                cx.tx,
                AppCommand::Edit(Edit::SetSolo {
                    lane,
                    solo: !row.solo,
                }),
            );
        }
    }
}

/// Double-click on a lane at frame `f` (snapped): a text clip to type into on a text lane, a clip of
/// the library's default reference on a style lane.
fn add_clip_at(cx: &Ctx, view: &TimelineView, lane: LaneId, f: i64) {
    let f = cx
        .snap
        .snap(f, &cx.doc.snap_targets(&[], Some(view.playhead)));
    match lane {
        LaneId::Text(track) => send(
            cx.tx,
            AppCommand::AddTextClipAndEdit {
                track,
                start: f,
                end: f + NEW_TEXT_FRAMES,
            },
        ),
        _ => {
            if let Some(e) = cx.library.default_reference() {
                send(
                    cx.tx,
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
