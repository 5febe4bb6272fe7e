//! The inspector (right, above the generation controls): the selected clip's lane, range, reference,
//! strength and prompt, or one strength for a multi-selection.

use std::sync::mpsc::Sender;

use eframe::egui::{self, RichText, Ui};

use super::{gesture_or_edit, send};
use crate::app::commands::AppCommand;
use crate::app::library::{style_name, StyleLibrary};
use crate::app::timeline_widget::{format_frame, lane_color, lane_title, parse_frame, TimeUnit};
use crate::app::Studio;
use crate::timeline::{ClipId, ClipRef, Edit, LaneId, StyleClip, TextClip, Timeline, MAX_STRENGTH};

impl Studio {
    pub(super) fn inspector(&mut self, ui: &mut Ui, tx: &Sender<AppCommand>) {
        ui.add_space(4.0);
        ui.heading("Inspector");
        let doc = self.editor.timeline();
        let sel = self.view.selected();
        match sel.as_slice() {
            [] => {
                ui.label(
                    RichText::new(
                        "Select a clip on the timeline to edit it.\nDouble-click an empty lane to \
                         add one.",
                    )
                    .weak(),
                );
                self.inspector_prompt = None;
            }
            [id] => {
                let Some((lane, clip)) = doc.clip(*id) else {
                    return;
                };
                let unit = self.timeline_ui.unit;
                clip_grid(ui, doc, &self.library, lane, clip, unit, tx);
                if let ClipRef::Text(t) = clip {
                    prompt_editor(ui, &mut self.inspector_prompt, t, tx);
                    prompt_place(ui, self.prompts.place(&t.prompt));
                }
                if let LaneId::Part(p) = lane {
                    ui.label(
                        RichText::new(format!(
                            "Overrides the whole-body style for the {} here.",
                            p.name()
                        ))
                        .weak()
                        .small(),
                    );
                }
            }
            many => multi_selection(ui, doc, many, tx),
        }
    }
}

/// A multi-selection edits one thing, the strength of its style clips (text clips have none),
/// starting from the first one's.
fn multi_selection(ui: &mut Ui, doc: &Timeline, many: &[ClipId], tx: &Sender<AppCommand>) {
    ui.label(format!("{} clips selected", many.len()));
    let style: Vec<_> = many
        .iter()
        .filter(|id| matches!(doc.clip(**id), Some((_, ClipRef::Style(_)))))
        .copied()
        .collect();
    if let Some((_, ClipRef::Style(first))) = style.first().and_then(|id| doc.clip(*id)) {
        let mut s = first.strength;
        let r = ui.add(egui::Slider::new(&mut s, 0.0..=MAX_STRENGTH).text("strength"));
        gesture_or_edit(
            &r,
            Edit::SetStrength {
                ids: style,
                strength: s,
            },
            tx,
        );
    }
}

fn clip_grid(
    ui: &mut Ui,
    doc: &Timeline,
    library: &StyleLibrary,
    lane: LaneId,
    clip: ClipRef<'_>,
    unit: TimeUnit,
    tx: &Sender<AppCommand>,
) {
    egui::Grid::new("inspector grid")
        .num_columns(2)
        .spacing([8.0, 6.0])
        .show(ui, |ui| {
            lane_row(ui, doc, lane, clip, tx);
            range_rows(ui, doc, clip, unit, tx);
            blend_row(ui, doc, clip, tx);
            if let ClipRef::Style(s) = clip {
                style_rows(ui, doc, library, s, tx);
            }
        });
}

fn lane_row(ui: &mut Ui, doc: &Timeline, lane: LaneId, clip: ClipRef<'_>, tx: &Sender<AppCommand>) {
    ui.label("Lane");
    ui.horizontal(|ui| {
        let (r, p) = ui.allocate_painter(egui::vec2(10.0, 10.0), egui::Sense::hover());
        p.rect_filled(r.rect, 2.0, lane_color(lane));
        match clip {
            ClipRef::Style(_) => lane_picker(ui, doc, lane, clip.id(), tx),
            ClipRef::Text(_) => {
                ui.label(lane_title(doc, lane));
            }
        }
    });
    ui.end_row();
}

/// The lanes a style clip may move to: the whole-body and part lanes, never a text lane.
fn lane_picker(ui: &mut Ui, doc: &Timeline, lane: LaneId, id: ClipId, tx: &Sender<AppCommand>) {
    egui::ComboBox::from_id_salt("lane picker")
        .selected_text(lane_title(doc, lane))
        .show_ui(ui, |ui| {
            for l in doc.lanes().into_iter().filter(|l| !l.is_text()) {
                if ui.selectable_label(l == lane, lane_title(doc, l)).clicked() && l != lane {
                    send(
                        tx,
                        AppCommand::Edit(Edit::MoveToLane {
                            ids: vec![id],
                            lane: l,
                        }),
                    );
                }
            }
        });
}

/// The cross-fade from the clip before into this one, centred on its start (0 = hard switch).
fn blend_row(ui: &mut Ui, doc: &Timeline, clip: ClipRef<'_>, tx: &Sender<AppCommand>) {
    let l = ui.label("Blend in");
    ui.horizontal(|ui| {
        let mut b = clip.blend_in();
        let r = ui
            .add(
                egui::DragValue::new(&mut b)
                    .range(0..=crate::timeline::MAX_BLEND)
                    .suffix(" f"),
            )
            .labelled_by(l.id)
            .on_hover_text(
                "Frames over which the clip before on this lane cross-fades into this one, \
                 centred on its start (0: a hard switch)",
            );
        gesture_or_edit(
            &r,
            Edit::SetBlend {
                id: clip.id(),
                frames: b,
            },
            tx,
        );
        let fps = doc.fps() as f32;
        ui.label(RichText::new(format!("{:.2} s", b as f32 / fps)).weak());
    });
    ui.end_row();
}

/// Start, end and length in frames, each with its time in seconds beside it.
/// A frame field in the ruler's unit: it shows and takes frames, seconds or timecode as the ruler
/// does (View > time unit), and drags in frames.
fn frame_field<'a>(
    v: &'a mut u32,
    range: std::ops::RangeInclusive<u32>,
    fps: u32,
    unit: TimeUnit,
) -> egui::DragValue<'a> {
    egui::DragValue::new(v)
        .range(range)
        .custom_formatter(move |n, _| {
            let s = format_frame(n.round().max(0.0) as u32, fps, unit);
            if unit == TimeUnit::Frames {
                format!("{s} f")
            } else {
                s
            }
        })
        .custom_parser(move |t| parse_frame(t, fps, unit))
}

fn range_rows(
    ui: &mut Ui,
    doc: &Timeline,
    clip: ClipRef<'_>,
    unit: TimeUnit,
    tx: &Sender<AppCommand>,
) {
    let (start, end) = (clip.start(), clip.end());
    let fps = doc.fps();
    // The other unit beside, weak: frames when the ruler shows time, seconds when it shows frames.
    let aside = |f: u32| match unit {
        TimeUnit::Frames => format!("{:.2} s", f as f32 / fps.max(1) as f32),
        _ => format!("{f} f"),
    };
    let l = ui.label("Start");
    ui.horizontal(|ui| {
        let mut s = start;
        let r = ui
            .add(frame_field(&mut s, 0..=end, fps, unit))
            .labelled_by(l.id);
        gesture_or_edit(
            &r,
            Edit::ResizeStart {
                id: clip.id(),
                new: i64::from(s),
            },
            tx,
        );
        ui.label(RichText::new(aside(start)).weak());
    });
    ui.end_row();
    let l = ui.label("End");
    ui.horizontal(|ui| {
        let mut e = end;
        let r = ui
            .add(frame_field(&mut e, start..=doc.frames(), fps, unit))
            .labelled_by(l.id);
        gesture_or_edit(
            &r,
            Edit::ResizeEnd {
                id: clip.id(),
                new: i64::from(e),
            },
            tx,
        );
        ui.label(RichText::new(aside(end)).weak());
    });
    ui.end_row();
    ui.label("Length");
    ui.label(format!(
        "{}  ·  {}",
        format_frame(end - start, fps, unit),
        aside(end - start)
    ));
    ui.end_row();
}

fn style_rows(
    ui: &mut Ui,
    doc: &Timeline,
    library: &StyleLibrary,
    s: &StyleClip,
    tx: &Sender<AppCommand>,
) {
    ui.label("Reference");
    let resolved = doc.resolve_reference(&s.reference);
    let name = style_name(&s.reference);
    egui::ComboBox::from_id_salt("reference picker")
        .selected_text(name)
        .show_ui(ui, |ui| {
            for e in library.usable() {
                if ui.selectable_label(e.path == resolved, &e.name).clicked() {
                    send(
                        tx,
                        AppCommand::Edit(Edit::SetReference {
                            ids: vec![s.id],
                            reference: e.path.clone(),
                        }),
                    );
                }
            }
        })
        .response
        .on_hover_text(resolved.display().to_string());
    ui.end_row();
    let l = ui.label("Strength");
    let mut st = s.strength;
    let r = ui
        .add(
            egui::Slider::new(&mut st, 0.0..=MAX_STRENGTH)
                .show_value(false)
                .text(format!("{:.2}", s.strength)),
        )
        .labelled_by(l.id);
    gesture_or_edit(
        &r,
        Edit::SetStrength {
            ids: vec![s.id],
            strength: st,
        },
        tx,
    );
    ui.end_row();
}

/// Where the prompt falls among the trained actions: the nearest and its similarity, in red when it
/// is outside them (the model will perform the nearest action it knows, or something between).
fn prompt_place(ui: &mut Ui, place: Option<&crate::model::vocabulary::Nearest>) {
    let Some(n) = place else {
        return;
    };
    let line = format!(
        "Nearest trained action: {} ({:.2}, like \"{}\")",
        n.action, n.similarity, n.caption
    );
    if n.outside {
        ui.label(
            RichText::new(format!(
                "Outside what this model was trained on. {line}. Help > About this model lists \
                 what it knows."
            ))
            .color(super::ERROR_RED)
            .small(),
        );
    } else {
        ui.label(RichText::new(line).weak().small());
    }
}

/// The prompt is edited in a draft (`slot`, keyed by clip) and sent as one edit on Enter or when
/// the field loses focus, not one edit per keystroke.
fn prompt_editor(
    ui: &mut Ui,
    slot: &mut Option<(ClipId, String)>,
    t: &TextClip,
    tx: &Sender<AppCommand>,
) {
    ui.add_space(4.0);
    ui.label("Prompt");
    let buf = match slot {
        Some((id, b)) if *id == t.id => b,
        slot => {
            *slot = Some((t.id, t.prompt.clone()));
            &mut slot.as_mut().expect("just set").1
        }
    };
    let r = ui.add(
        egui::TextEdit::multiline(buf)
            .desired_rows(2)
            .desired_width(f32::INFINITY)
            .hint_text("a person walks forward")
            .return_key(None),
    );
    if !r.has_focus() && !r.lost_focus() && *buf != t.prompt {
        // Changed elsewhere (undo, inline edit): follow the document.
        *buf = t.prompt.clone();
    }
    let enter =
        r.has_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter) && !i.modifiers.shift);
    if (r.lost_focus() || enter) && *buf != t.prompt {
        send(
            tx,
            AppCommand::Edit(Edit::SetPrompt {
                id: t.id,
                prompt: buf.trim().to_string(),
            }),
        );
    }
    ui.label(
        RichText::new("Enter commits · shift+Enter: new line")
            .weak()
            .small(),
    );
}
