//! Clips: selection (click, ctrl-click, shift-click), move and resize drags, style drops, painting,
//! and the inline prompt editor of text clips.

use std::sync::mpsc::Sender;

use eframe::egui::{
    self, Align2, Color32, CornerRadius, CursorIcon, FontId, Id, Key, Pos2, Rect, Response, Role,
    Sense, Stroke, StrokeKind, Ui, Vec2, WidgetInfo,
};

use super::lanes::Row;
use super::{
    clip_access_label, clip_label, send, AppCommand, ClipId, ClipRef, Ctx, DragKind, DragOp, Edit,
    InlineEdit, LaneId, StyleDrag, Timeline, TimelineView, TimelineWidget, EDGE,
};

/// One clip as laid out in this frame.
struct ClipItem<'c> {
    lane: LaneId,
    clip: ClipRef<'c>,
    rect: Rect,
    /// Whether it was selected when the frame began (before this frame's clicks).
    selected: bool,
}

impl ClipItem<'_> {
    /// Which part is under the pointer: an edge resizes, the body moves.
    fn zone(&self, p: Pos2) -> DragKind {
        let edge = (self.rect.width() / 4.0).min(EDGE);
        if p.x <= self.rect.left() + edge {
            DragKind::ResizeStart
        } else if p.x >= self.rect.right() - edge {
            DragKind::ResizeEnd
        } else {
            DragKind::Move
        }
    }
}

/// Side of the blend grip's hit square, points (the dot drawn in it is smaller): large enough to hit
/// at once, and placed clear of the resize edge ([`EDGE`]).
const BLEND_GRIP: f32 = 14.0;

/// A clip whose file is missing: dark red, as Blender shows a missing texture in its own colour.
const MISSING_FILL: Color32 = Color32::from_rgb(120, 30, 36);

fn is_missing(cx: &Ctx, clip: &ClipRef<'_>) -> bool {
    let missing = cx.marks.missing_files;
    match clip {
        ClipRef::Style(c) => {
            !missing.is_empty() && missing.contains(&cx.doc.resolve_reference(&c.reference))
        }
        ClipRef::Text(_) => false,
    }
}

fn is_unknown(cx: &Ctx, clip: &ClipRef<'_>) -> bool {
    matches!(clip, ClipRef::Text(t) if cx.marks.unknown_prompts.contains(&t.id))
}

impl TimelineWidget {
    /// One clip of `row`, unless it is scrolled out of view.
    pub(super) fn show_clip(
        &mut self,
        ui: &mut Ui,
        cx: &Ctx,
        view: &mut TimelineView,
        row: &Row,
        clip: ClipRef<'_>,
    ) {
        let lay = &cx.lay;
        let x0 = lay.map.x(clip.start() as f32);
        let x1 = lay.map.x(clip.end() as f32);
        if x1 < lay.lanes_left || x0 > lay.rect.right() {
            return;
        }
        let rect = Rect::from_min_max(
            Pos2::new(x0, row.rect.top() + 3.0),
            Pos2::new(x1, row.rect.bottom() - 3.0),
        );
        let cid = cx.id.with(("clip", clip.id()));
        let resp = ui.interact(rect.intersect(lay.lanes_rect), cid, Sense::click_and_drag());
        let access = if is_missing(cx, &clip) {
            format!("{} (file missing)", clip_access_label(row.lane, &clip))
        } else if is_unknown(cx, &clip) {
            format!(
                "{} (outside the trained actions)",
                clip_access_label(row.lane, &clip)
            )
        } else {
            clip_access_label(row.lane, &clip)
        };
        resp.widget_info(|| WidgetInfo::labeled(Role::Button, true, &access));
        let item = ClipItem {
            lane: row.lane,
            clip,
            rect,
            selected: view.selection.contains(&clip.id()),
        };

        if let Some(p) = resp.hover_pos() {
            let icon = match item.zone(p) {
                DragKind::Move => CursorIcon::Grab,
                _ => CursorIcon::ResizeHorizontal,
            };
            ui.ctx().set_cursor_icon(icon);
        }
        if resp.clicked() || resp.secondary_clicked() || resp.drag_started() {
            self.click_clip(ui, cx.doc, view, &item, &resp);
        }
        if resp.drag_started_by(egui::PointerButton::Primary) {
            self.start_clip_drag(ui, cx, view, &item, &resp);
        }
        if resp.dragged_by(egui::PointerButton::Primary) || resp.drag_stopped() {
            self.update_clip_drag(ui, cx, &resp);
        }
        if resp.double_clicked() {
            if let ClipRef::Text(t) = clip {
                self.editing = Some(InlineEdit::new(t.id, t.prompt.clone()));
            }
        }
        if let ClipRef::Style(_) = clip {
            if let Some(p) = resp.dnd_release_payload::<StyleDrag>() {
                send(
                    cx.tx,
                    AppCommand::Edit(Edit::SetReference {
                        ids: vec![clip.id()],
                        reference: p.path.clone(),
                    }),
                );
            }
        }
        resp.context_menu(|ui| self.clip_menu(ui, cx, view, row.lane, &clip));
        self.paint_clip(ui, cx, row, &item, resp.hovered());
        if clip.start() > 0 {
            self.blend_grip(ui, cx, &item);
        }
    }

    /// The blend handle: a grip on the clip's top edge where its cross-fade from the clip before
    /// ends (the blend is centred on the boundary, so at `start + blend / 2`). Dragging it right
    /// lengthens the blend, as one undo step; at the boundary it is a hard switch.
    fn blend_grip(&mut self, ui: &mut Ui, cx: &Ctx, item: &ClipItem<'_>) {
        let (start, blend) = (item.clip.start(), item.clip.blend_in());
        let map = &cx.lay.map;
        let x = map
            .x(start as f32 + blend as f32 / 2.0)
            .max(item.rect.left() + EDGE + BLEND_GRIP / 2.0);
        let grip = Rect::from_center_size(
            Pos2::new(x, item.rect.top() + BLEND_GRIP / 2.0),
            Vec2::splat(BLEND_GRIP),
        );
        let id = cx.id.with(("blend", item.clip.id()));
        let resp = ui.interact(grip.intersect(cx.lay.lanes_rect), id, Sense::drag());
        let label = format!("blend in at frame {start} on {}: {blend} frames", item.lane);
        resp.widget_info(|| WidgetInfo::labeled(Role::Slider, true, &label));
        if resp.hovered() || resp.dragged() {
            ui.ctx().set_cursor_icon(CursorIcon::ResizeHorizontal);
        }
        if resp.drag_started_by(egui::PointerButton::Primary) {
            self.drag = Some(DragOp {
                kind: DragKind::Blend,
                ids: vec![item.clip.id()],
                origin: map.frame(x),
                edges: Vec::new(),
                targets: Vec::new(),
                edge: start,
                scroll_at_start: 0.0,
            });
        }
        let dragging = self
            .drag
            .as_ref()
            .is_some_and(|d| d.kind == DragKind::Blend && d.ids == [item.clip.id()]);
        if dragging && (resp.dragged() || resp.drag_stopped()) {
            if let Some(f) = cx.lay.pointer_frame(ui) {
                let frames = (2.0 * (f - start as f32)).round().max(0.0) as u32;
                send(
                    cx.tx,
                    AppCommand::GestureUpdate(Edit::SetBlend {
                        id: item.clip.id(),
                        frames,
                    }),
                );
            }
            if resp.drag_stopped() {
                self.drag = None;
                send(cx.tx, AppCommand::GestureEnd);
            }
        }
        let painter = ui.painter_at(cx.lay.lanes_rect);
        let strong = resp.hovered() || dragging;
        painter.circle_filled(
            grip.center(),
            if strong { 4.0 } else { 3.0 },
            Color32::from_white_alpha(if strong { 230 } else { 150 }),
        );
        if dragging {
            painter.text(
                grip.center_top() - Vec2::new(0.0, 2.0),
                Align2::CENTER_BOTTOM,
                format!("blend {blend}"),
                FontId::proportional(12.0),
                Color32::WHITE,
            );
        }
    }

    /// Selection on a press: a right-click or drag keeps a selection that has the clip (adding it
    /// otherwise), ctrl toggles, shift selects a range, a plain click selects only this clip.
    fn click_clip(
        &mut self,
        ui: &Ui,
        doc: &Timeline,
        view: &mut TimelineView,
        item: &ClipItem<'_>,
        resp: &Response,
    ) {
        let id = item.clip.id();
        let m = ui.input(|i| i.modifiers);
        let is_drag = resp.drag_started();
        if resp.secondary_clicked() || is_drag {
            if !item.selected {
                if !(m.command || m.shift) {
                    view.selection.clear();
                }
                view.selection.insert(id);
            }
        } else if m.command {
            if !view.selection.remove(&id) {
                view.selection.insert(id);
            }
        } else if m.shift {
            self.select_range(doc, view, item.lane, id);
        } else {
            view.selection.clear();
            view.selection.insert(id);
        }
        if !m.shift {
            self.anchor = Some(id);
        }
    }

    /// A primary drag begins: the edge under the press resizes this clip, the body moves the
    /// selection.
    fn start_clip_drag(
        &mut self,
        ui: &Ui,
        cx: &Ctx,
        view: &TimelineView,
        item: &ClipItem<'_>,
        resp: &Response,
    ) {
        let press = ui
            .input(|i| i.pointer.press_origin())
            .or(resp.interact_pointer_pos())
            .unwrap_or(item.rect.center());
        let kind = item.zone(press);
        let ids: Vec<ClipId> = if kind == DragKind::Move {
            view.selected()
        } else {
            vec![item.clip.id()]
        };
        let edge = match kind {
            DragKind::ResizeStart => item.clip.start(),
            _ => item.clip.end(),
        };
        self.drag = Some(DragOp {
            kind,
            edges: cx.doc.clip_edges(&ids),
            targets: cx.doc.snap_targets(&ids, Some(view.playhead)),
            ids,
            origin: cx.lay.map.frame(press.x),
            edge,
            scroll_at_start: view.scroll_frame,
        });
    }

    /// While a clip is dragged (and when it is let go): a gesture update with the total, snapped
    /// delta; the release ends the gesture.
    fn update_clip_drag(&mut self, ui: &Ui, cx: &Ctx, resp: &Response) {
        if let (Some(d), Some(f)) = (self.drag.as_ref(), cx.lay.pointer_frame(ui)) {
            let snap = cx.snap;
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
                send(cx.tx, AppCommand::GestureUpdate(e));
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
            send(cx.tx, AppCommand::GestureEnd);
        }
    }

    /// The clip's body, outline, edge grips and label, or the inline editor while it is edited.
    fn paint_clip(&mut self, ui: &mut Ui, cx: &Ctx, row: &Row, item: &ClipItem<'_>, hovered: bool) {
        let (crect, lanes_rect) = (item.rect, cx.lay.lanes_rect);
        let missing = is_missing(cx, &item.clip);
        let mut fill = if missing {
            MISSING_FILL
        } else if row.muted {
            row.color.gamma_multiply(0.35)
        } else {
            row.color
        };
        if hovered {
            fill = fill.gamma_multiply(1.15);
        }
        let painter = ui.painter_at(lanes_rect);
        painter.rect_filled(crect, CornerRadius::same(5), fill);
        let unknown = is_unknown(cx, &item.clip);
        let stroke = if item.selected {
            Stroke::new(2.0, Color32::WHITE)
        } else if unknown {
            Stroke::new(2.0, Color32::from_rgb(255, 110, 100))
        } else {
            Stroke::new(1.0, Color32::from_black_alpha(120))
        };
        painter.rect_stroke(crect, CornerRadius::same(5), stroke, StrokeKind::Inside);
        // A blend: a diagonal across the frames where the clip before fades into this one.
        let blend = item.clip.blend_in();
        if blend > 0 {
            let map = &cx.lay.map;
            let start = item.clip.start() as f32;
            let (x0, x1) = (
                map.x(start - blend as f32 / 2.0),
                map.x(start + blend as f32 / 2.0),
            );
            painter.line_segment(
                [
                    Pos2::new(x0, crect.bottom() - 2.0),
                    Pos2::new(x1, crect.top() + 2.0),
                ],
                Stroke::new(2.0, Color32::from_white_alpha(170)),
            );
        }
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
        let editing_this = self
            .editing
            .as_ref()
            .is_some_and(|e| e.id == item.clip.id());
        if !editing_this && crect.width() > 14.0 {
            let text_rect = crect.shrink2(Vec2::new(7.0, 0.0)).intersect(lanes_rect);
            painter.with_clip_rect(text_rect).text(
                Pos2::new(text_rect.left().max(crect.left() + 7.0), crect.center().y),
                Align2::LEFT_CENTER,
                if missing {
                    format!("missing: {}", clip_label(&item.clip))
                } else if unknown {
                    format!("{} (not a trained action)", clip_label(&item.clip))
                } else {
                    clip_label(&item.clip)
                },
                FontId::proportional(13.0),
                Color32::WHITE,
            );
        }
        if editing_this {
            self.inline_editor(ui, crect, cx.tx);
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
}
