//! Geometry of one frame of the widget (rects, the frame ↔ x mapping, zoom and pan), and what is
//! drawn in and over the time area around the lanes: the header corner, the ruler (scrub, loop
//! region, ticks), the timeline end, loop and playhead overlays, and the horizontal scrollbar.

use eframe::egui::{
    self, Align2, Color32, FontId, Pos2, Rect, Role, Sense, Stroke, Ui, Vec2, WidgetInfo,
};

use super::{
    format_frame, menus, send, AppCommand, Ctx, DragKind, DragOp, Edit, TimeUnit, TimelineView,
    TimelineWidget, UICommand, HEADER_WIDTH, LANE_HEIGHT, MAX_PPF, MIN_PPF, RULER_HEIGHT,
    SCROLLBAR_HEIGHT,
};

/// Width of the project end's drag handle on the ruler.
const END_HANDLE_WIDTH: f32 = 12.0;

/// Pixel ↔ frame mapping of one frame of the widget.
#[derive(Clone, Copy, Debug)]
pub(super) struct Mapping {
    left: f32,
    ppf: f32,
    scroll: f32,
}

impl Mapping {
    pub(super) fn x(&self, frame: f32) -> f32 {
        self.left + (frame - self.scroll) * self.ppf
    }
    pub(super) fn frame(&self, x: f32) -> f32 {
        (x - self.left) / self.ppf + self.scroll
    }
}

/// Where the parts of the widget are in this frame, and the mapping after this frame's zoom and pan.
pub(super) struct Layout {
    /// The whole widget.
    pub(super) rect: Rect,
    /// Left edge of the time area (the right of the header column).
    pub(super) lanes_left: f32,
    /// Bottom of the lanes (of the last one that fits).
    pub(super) lanes_bottom: f32,
    pub(super) ruler: Rect,
    pub(super) lanes_rect: Rect,
    pub(super) scrollbar: Rect,
    pub(super) map: Mapping,
    /// How far, in frames, the view may scroll before frame 0 and past the end.
    pub(super) margin: f32,
}

impl Layout {
    /// Lay out `rect` for `lane_count` lanes. Zoom (ctrl+wheel, around the pointer) and pan (wheel)
    /// are applied to `view` first, and its scroll clamped, so nothing reads a stale mapping.
    pub(super) fn new(
        ui: &Ui,
        rect: Rect,
        lane_count: usize,
        frames: u32,
        view: &mut TimelineView,
    ) -> Self {
        let lanes_left = rect.left() + HEADER_WIDTH;
        let ruler = Rect::from_min_max(
            Pos2::new(lanes_left, rect.top()),
            Pos2::new(rect.right(), rect.top() + RULER_HEIGHT),
        );
        let lanes_bottom = (rect.top() + RULER_HEIGHT + LANE_HEIGHT * lane_count as f32)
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

        let time_area = ruler.union(lanes_rect).union(scrollbar);
        zoom_and_pan(ui, view, time_area, lanes_left);
        let visible_frames = visible_frames.min(ruler.width() / view.pixels_per_frame);
        let margin = 20.0 / view.pixels_per_frame;
        // A timeline shorter than the view may still sit at frame 0, so shortening it (the end
        // marker's drag) does not scroll the view under the pointer.
        view.scroll_frame = view
            .scroll_frame
            .clamp(-margin, (frames as f32 - visible_frames + margin).max(0.0));
        let map = Mapping {
            left: lanes_left,
            ppf: view.pixels_per_frame,
            scroll: view.scroll_frame,
        };
        Layout {
            rect,
            lanes_left,
            lanes_bottom,
            ruler,
            lanes_rect,
            scrollbar,
            map,
            margin,
        }
    }

    /// The (fractional) frame under the pointer, if there is one.
    pub(super) fn pointer_frame(&self, ui: &Ui) -> Option<f32> {
        ui.input(|i| i.pointer.interact_pos())
            .map(|p| self.map.frame(p.x))
    }
}

/// Zoom (ctrl+wheel, around the pointer) and pan (wheel) while the pointer is over `time_area`.
fn zoom_and_pan(ui: &Ui, view: &mut TimelineView, time_area: Rect, lanes_left: f32) {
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
}

/// Ruler tick spacing in frames: the smallest "nice" step at least `min_px` apart.
fn tick_step(ppf: f32, fps: u32, unit: TimeUnit) -> u32 {
    let seconds = unit != TimeUnit::Frames;
    let min_px = if unit == TimeUnit::Timecode {
        72.0
    } else {
        64.0
    };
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
        .find(|&s| s as f32 * ppf >= min_px)
        .unwrap_or(600 * unit)
}

impl TimelineWidget {
    /// Header column corner: frames / seconds toggle.
    pub(super) fn ruler_unit_toggle(&self, ui: &mut Ui, cx: &Ctx) {
        let lay = &cx.lay;
        let corner = Rect::from_min_max(
            lay.rect.min,
            Pos2::new(lay.lanes_left - 1.0, lay.ruler.bottom()),
        );
        cx.painter.rect_filled(corner, 0.0, cx.visuals.panel_fill);
        let unit = self.unit.name();
        if ui
            .put(
                corner.shrink(3.0),
                egui::Button::new(format!("Ruler: {unit}")).small(),
            )
            .on_hover_text("Count time in frames, seconds or timecode")
            .clicked()
        {
            send(cx.tx, AppCommand::Ui(UICommand::CycleTimeUnit));
        }
    }

    /// The ruler: scrub (click/drag), loop region (shift+drag), context menu.
    pub(super) fn ruler(&mut self, ui: &mut Ui, cx: &Ctx, view: &mut TimelineView) {
        let (lay, frames) = (&cx.lay, cx.frames);
        let rresp = ui.interact(lay.ruler, cx.id.with("ruler"), Sense::click_and_drag());
        rresp.widget_info(|| WidgetInfo::labeled(Role::Slider, true, "timeline ruler"));
        if rresp.drag_started() && ui.input(|i| i.modifiers.shift) {
            let f = ui
                .input(|i| i.pointer.press_origin())
                .map_or(0.0, |p| lay.map.frame(p.x));
            self.drag = Some(DragOp {
                kind: DragKind::Loop {
                    anchor: f.round().clamp(0.0, frames as f32) as u32,
                },
                ids: vec![],
                origin: f,
                edges: vec![],
                targets: cx.doc.snap_targets(&[], Some(view.playhead)),
                edge: 0,
                scroll_at_start: view.scroll_frame,
            });
        }
        let looping = matches!(
            self.drag.as_ref().map(|d| d.kind),
            Some(DragKind::Loop { .. })
        );
        if looping && (rresp.dragged() || rresp.drag_stopped()) {
            if let (Some(d), Some(f)) = (self.drag.as_ref(), lay.pointer_frame(ui)) {
                if let DragKind::Loop { anchor } = d.kind {
                    let f = cx
                        .snap
                        .snap(f.round() as i64, &d.targets)
                        .clamp(0, i64::from(frames)) as u32;
                    let (a, b) = (anchor.min(f), anchor.max(f));
                    if b > a {
                        send(
                            cx.tx,
                            AppCommand::GestureUpdate(Edit::SetLoop {
                                region: Some((a, b)),
                            }),
                        );
                    }
                }
            }
            if rresp.drag_stopped() {
                self.drag = None;
                send(cx.tx, AppCommand::GestureEnd);
            }
        } else if rresp.is_pointer_button_down_on() || rresp.clicked() {
            if let Some(f) = lay.pointer_frame(ui) {
                view.playhead = (f.round().max(0.0) as u32).min(frames.saturating_sub(1));
            }
        }
        let playhead = view.playhead;
        rresp.context_menu(|ui| menus::ruler_menu(ui, cx, playhead));
    }

    /// The project's end on the ruler: a handle that sets the length by dragging (one undo step).
    pub(super) fn end_marker(&mut self, ui: &mut Ui, cx: &Ctx) {
        let lay = &cx.lay;
        let x = lay.map.x(cx.frames as f32);
        if x < lay.lanes_left - 6.0 || x > lay.rect.right() + 6.0 {
            return;
        }
        let handle = Rect::from_center_size(
            Pos2::new(x, lay.ruler.center().y),
            Vec2::new(END_HANDLE_WIDTH, lay.ruler.height()),
        );
        let r = ui.interact(handle, cx.id.with("end marker"), Sense::drag());
        r.widget_info(|| WidgetInfo::labeled(Role::Slider, true, "project end marker"));
        let r = r.on_hover_text(format!(
            "Project end: {}. Drag to change the length.",
            format_frame(cx.frames, cx.fps, self.unit)
        ));
        if r.hovered() || r.dragged() {
            ui.ctx().set_cursor_icon(egui::CursorIcon::ResizeHorizontal);
        }
        if r.dragged() {
            if let Some(f) = lay.pointer_frame(ui) {
                let frames = f.round().clamp(
                    crate::timeline::MIN_CLIP_FRAMES as f32,
                    crate::timeline::MAX_FRAMES as f32,
                ) as u32;
                if frames != cx.frames {
                    send(cx.tx, AppCommand::GestureUpdate(Edit::SetLength { frames }));
                }
            }
        }
        if r.drag_stopped() {
            send(cx.tx, AppCommand::GestureEnd);
        }
        let color = if r.hovered() || r.dragged() {
            Color32::WHITE
        } else {
            Color32::from_rgb(200, 200, 210)
        };
        cx.painter.line_segment(
            [
                Pos2::new(x, lay.ruler.top()),
                Pos2::new(x, lay.lanes_bottom),
            ],
            Stroke::new(1.5, color.gamma_multiply(0.6)),
        );
        cx.painter.add(egui::Shape::convex_polygon(
            vec![
                Pos2::new(x, lay.ruler.top() + 2.0),
                Pos2::new(x, lay.ruler.bottom() - 2.0),
                Pos2::new(x - 7.0, lay.ruler.bottom() - 2.0),
                Pos2::new(x - 7.0, lay.ruler.top() + 8.0),
            ],
            color,
            Stroke::NONE,
        ));
    }

    /// The horizontal scrollbar: drag the thumb (or anywhere in the bar) to scroll.
    pub(super) fn scrollbar(&mut self, ui: &mut Ui, cx: &Ctx, view: &mut TimelineView) {
        let (scrollbar, margin) = (cx.lay.scrollbar, cx.lay.margin);
        let total = cx.frames as f32 + 2.0 * margin;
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
        let sresp = ui.interact(scrollbar, cx.id.with("scrollbar"), Sense::click_and_drag());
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
        let visuals = &cx.visuals;
        cx.painter
            .rect_filled(scrollbar, 4.0, visuals.faint_bg_color);
        cx.painter.rect_filled(
            thumb,
            4.0,
            if sresp.hovered() || sresp.dragged() {
                visuals.widgets.hovered.bg_fill
            } else {
                visuals.widgets.inactive.bg_fill
            },
        );
    }
}

/// The ruler's background, ticks and labels, and the tick lines down through the lanes.
pub(super) fn paint_ticks(cx: &Ctx, view: &TimelineView, unit: TimeUnit) {
    let (lay, painter, visuals) = (&cx.lay, &cx.painter, &cx.visuals);
    let (ruler, map) = (lay.ruler, lay.map);
    painter.rect_filled(ruler, 0.0, visuals.panel_fill);
    let step = tick_step(view.pixels_per_frame, cx.fps, unit);
    let first = (map.frame(ruler.left()).max(0.0) as u32 / step) * step;
    let last = map.frame(ruler.right()).min(cx.frames as f32) as u32;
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
            [Pos2::new(x, ruler.bottom()), Pos2::new(x, lay.lanes_bottom)],
            Stroke::new(1.0, Color32::from_white_alpha(10)),
        );
        painter.text(
            Pos2::new(x + 3.0, ruler.top() + 3.0),
            Align2::LEFT_TOP,
            format_frame(f, cx.fps, unit),
            FontId::proportional(11.0),
            visuals.text_color(),
        );
        f += step;
    }
}

/// Marker flags and names on the ruler.
const MARKER: Color32 = Color32::from_rgb(240, 200, 80);

/// Over ruler and lanes: the shade past the timeline's end, the loop region and the playhead.
pub(super) fn paint_overlays(cx: &Ctx, view: &TimelineView) {
    let (lay, painter) = (&cx.lay, &cx.painter);
    let (rect, ruler, map, lanes_bottom) = (lay.rect, lay.ruler, lay.map, lay.lanes_bottom);
    // End of the timeline.
    let end_x = map.x(cx.frames as f32);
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
    // Locked frames: a grey bar at the ruler's foot and a veil over the lanes.
    for &(s, e) in cx.doc.locks() {
        let r = Rect::from_min_max(
            Pos2::new(map.x(s as f32).max(lay.lanes_left), ruler.top()),
            Pos2::new(map.x(e as f32).min(rect.right()), lanes_bottom),
        );
        if r.width() > 0.0 {
            painter.rect_filled(r, 0.0, Color32::from_white_alpha(14));
            let bar = Rect::from_min_max(
                Pos2::new(r.left(), ruler.bottom() - 6.0),
                Pos2::new(r.right(), ruler.bottom()),
            );
            // Grey, where the loop region is blue; the ruler's menu names it.
            painter.rect_filled(bar, 0.0, Color32::from_rgb(150, 150, 165));
        }
    }
    // Loop region, shaded over ruler and lanes.
    if let Some((s, e)) = cx.doc.loop_region() {
        let r = Rect::from_min_max(
            Pos2::new(map.x(s as f32).max(lay.lanes_left), ruler.top()),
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
    // Markers: a flag at the ruler's top with its name, and a faint line down the lanes.
    let markers = cx.doc.markers();
    for (k, m) in markers.iter().enumerate() {
        let x = map.x(m.frame as f32);
        if x < lay.lanes_left || x > rect.right() {
            continue;
        }
        painter.line_segment(
            [Pos2::new(x, ruler.top()), Pos2::new(x, lanes_bottom)],
            Stroke::new(1.0, MARKER.gamma_multiply(0.35)),
        );
        painter.add(egui::Shape::convex_polygon(
            vec![
                Pos2::new(x, ruler.top()),
                Pos2::new(x + 7.0, ruler.top()),
                Pos2::new(x + 7.0, ruler.top() + 5.0),
                Pos2::new(x, ruler.top() + 10.0),
            ],
            MARKER,
            Stroke::NONE,
        ));
        // The name, cut where the next marker begins.
        let room = markers
            .get(k + 1)
            .map_or(rect.right(), |n| map.x(n.frame as f32))
            .min(rect.right())
            - x
            - 12.0;
        if room > 12.0 {
            let galley = painter.layout(
                m.name.clone(),
                egui::FontId::proportional(11.0),
                MARKER,
                room,
            );
            let clip = Rect::from_min_max(
                Pos2::new(x + 9.0, ruler.top()),
                Pos2::new(x + 9.0 + room, ruler.top() + 13.0),
            );
            // On a dark plate, so the name stays readable over the ruler's numbers.
            let clipped = painter.with_clip_rect(clip);
            let plate = Rect::from_min_size(
                Pos2::new(x + 8.0, ruler.top()),
                galley.size() + egui::vec2(3.0, 0.0),
            );
            clipped.rect_filled(plate, 2.0, Color32::from_black_alpha(200));
            clipped.galley(Pos2::new(x + 9.0, ruler.top()), galley, MARKER);
        }
    }
    // Playhead.
    let px = map.x(view.playhead as f32);
    if px >= lay.lanes_left && px <= rect.right() {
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
}
