//! Context menus: a lane's background, a clip, the ruler.

use std::sync::mpsc::Sender;

use eframe::egui::{self, Ui};

use crate::app::commands::UICommand;

use super::{
    lane_title, send, AppCommand, ClipId, ClipRef, Ctx, Edit, InlineEdit, LaneId, TimelineView,
    TimelineWidget, NEW_STYLE_FRAMES, NEW_TEXT_FRAMES,
};

impl TimelineWidget {
    /// The right-click menu of a lane's background; `frame` is where it was opened.
    pub(super) fn lane_menu(
        &mut self,
        ui: &mut Ui,
        cx: &Ctx,
        view: &TimelineView,
        lane: LaneId,
        frame: i64,
    ) {
        let (doc, library, tx) = (cx.doc, cx.library, cx.tx);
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
        if command_entry(ui, UICommand::SplitAtPlayhead, true) {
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

    /// The right-click menu of a clip (acting on the selection when the clip is in it).
    pub(super) fn clip_menu(
        &mut self,
        ui: &mut Ui,
        cx: &Ctx,
        view: &TimelineView,
        lane: LaneId,
        clip: &ClipRef<'_>,
    ) {
        let (doc, library, tx) = (cx.doc, cx.library, cx.tx);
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
        if command_entry(ui, UICommand::SplitAtPlayhead, can_split) {
            send(
                tx,
                AppCommand::Edit(Edit::SplitAt {
                    ids: Some(vec![clip.id()]),
                    frame: ph,
                }),
            );
            ui.close();
        }
        if command_entry(ui, UICommand::Duplicate, true) {
            send(tx, AppCommand::Edit(Edit::Duplicate { ids: ids.clone() }));
            ui.close();
        }
        if command_entry(ui, UICommand::Delete, true) {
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

/// The ruler's right-click menu: markers, the project's end, the loop region and locks.
pub(super) fn ruler_menu(ui: &mut Ui, cx: &Ctx, playhead: u32) {
    marker_entries(ui, cx, playhead);
    ui.separator();
    let end = (playhead + 1).max(crate::timeline::MIN_CLIP_FRAMES);
    if ui
        .add_enabled(
            end != cx.frames,
            egui::Button::new(format!("End the project after the playhead ({end} frames)")),
        )
        .clicked()
    {
        send(cx.tx, AppCommand::Edit(Edit::SetLength { frames: end }));
        ui.close();
    }
    if ui
        .add_enabled(
            cx.doc.loop_region().is_some(),
            egui::Button::new("Clear loop region"),
        )
        .clicked()
    {
        send(cx.tx, AppCommand::Edit(Edit::SetLoop { region: None }));
        ui.close();
    }
    if let Some((a, b)) = cx.doc.loop_region() {
        for (locked, text) in [(true, "Lock"), (false, "Unlock")] {
            if ui
                .button(format!(
                    "{text} frames {a}–{b} of the take (the loop region)"
                ))
                .clicked()
            {
                send(
                    cx.tx,
                    AppCommand::Edit(Edit::SetLock {
                        start: a,
                        end: b,
                        locked,
                    }),
                );
                ui.close();
            }
        }
    }
    if !cx.doc.locks().is_empty() && ui.button("Unlock the whole take").clicked() {
        send(
            cx.tx,
            AppCommand::Edit(Edit::SetLock {
                start: 0,
                end: cx.frames,
                locked: false,
            }),
        );
        ui.close();
    }
    ui.label(
        egui::RichText::new(
            "Shift+drag in the ruler sets a loop; drag the end marker to resize. Locked frames \
             stay exactly as they are when the rest regenerates.",
        )
        .weak(),
    );
}

/// Add a marker at the playhead, or rename or remove the one there (within a few pixels).
fn marker_entries(ui: &mut Ui, cx: &Ctx, playhead: u32) {
    let tol = (cx.lay.map.frame(6.0) - cx.lay.map.frame(0.0))
        .abs()
        .max(0.5);
    let near = cx
        .doc
        .markers()
        .iter()
        .filter(|m| (m.frame as f32 - playhead as f32).abs() <= tol)
        .min_by_key(|m| m.frame.abs_diff(playhead));
    let Some(m) = near else {
        if command_entry(ui, UICommand::AddMarker, true) {
            send(cx.tx, AppCommand::Ui(UICommand::AddMarker));
            ui.close();
        }
        return;
    };
    // The name being typed lives in egui's memory until Enter renames the marker (one undo step).
    let id = cx.id.with(("marker name", m.frame));
    let mut name = ui
        .data_mut(|d| d.get_temp::<String>(id))
        .unwrap_or_else(|| m.name.clone());
    ui.horizontal(|ui| {
        ui.label("Marker");
        let r = ui.text_edit_singleline(&mut name);
        if r.changed() {
            ui.data_mut(|d| d.insert_temp(id, name.clone()));
        }
        if r.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter)) {
            send(
                cx.tx,
                AppCommand::Edit(Edit::RenameMarker {
                    frame: m.frame,
                    name: name.clone(),
                }),
            );
            ui.data_mut(|d| d.remove::<String>(id));
            ui.close();
        }
    });
    if ui
        .button(format!("Remove the marker \"{}\"", m.name))
        .clicked()
    {
        send(
            cx.tx,
            AppCommand::Edit(Edit::RemoveMarker { frame: m.frame }),
        );
        ui.close();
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

/// A context-menu entry for a command of the shortcut table: its name and shortcut come from the
/// table, so the menu, the context menu and the key always agree. The caller sends the edit for the
/// clicked clip (the menu bar's command acts on the selection).
fn command_entry(ui: &mut Ui, cmd: UICommand, enabled: bool) -> bool {
    let mut b = egui::Button::new(cmd.text());
    if let Some(sc) = cmd.primary_shortcut() {
        b = b.shortcut_text(ui.ctx().format_shortcut(&sc));
    }
    ui.add_enabled(enabled, b).clicked()
}
