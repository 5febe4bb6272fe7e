//! Unit tests of the timeline edits, history, snapping and compile.

use std::path::PathBuf;

use flexmogen::timeline::*;

fn text(tl: &mut Timeline, start: i64, end: i64, prompt: &str) -> ClipId {
    tl.apply(Edit::AddTextClip {
        track: 0,
        start,
        end,
        prompt: prompt.into(),
    })
    .unwrap()
    .created[0]
}

fn style(tl: &mut Timeline, lane: LaneId, start: i64, end: i64, name: &str) -> ClipId {
    tl.apply(Edit::AddStyleClip {
        lane,
        start,
        end,
        reference: PathBuf::from(format!("styles/{name}.bvh")),
        strength: 1.0,
    })
    .unwrap()
    .created[0]
}

/// `a/b/../c` as `a/c`, without touching the disk.
fn lexical(p: &std::path::Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

fn span(tl: &Timeline, id: ClipId) -> (u32, u32) {
    let (_, c) = tl.clip(id).unwrap();
    (c.start(), c.end())
}

#[test]
fn add_clips_into_the_gap_and_clamps_to_the_timeline() {
    let mut tl = Timeline::new(100);
    let a = text(&mut tl, 10, 40, "walk");
    // Runs into `a`: clipped at its start.
    let b = text(&mut tl, -5, 30, "stand");
    assert_eq!(span(&tl, b), (0, 10));
    // Past the end: clamped.
    let c = text(&mut tl, 80, 500, "run");
    assert_eq!(span(&tl, c), (80, 100));
    assert_eq!(span(&tl, a), (10, 40));
    // Starting inside a clip: refused, nothing changes.
    let before = tl.clone();
    let err = tl.apply(Edit::AddTextClip {
        track: 0,
        start: 20,
        end: 60,
        prompt: "x".into(),
    });
    assert!(matches!(err, Err(EditError::NoRoom { .. })));
    assert_eq!(tl, before);
    // Too short a gap.
    assert!(tl
        .apply(Edit::AddTextClip {
            track: 0,
            start: 78,
            end: 80,
            prompt: "x".into()
        })
        .is_err());
}

#[test]
fn split_keeps_left_id_and_creates_the_right_part() {
    let mut tl = Timeline::new(100);
    let a = text(&mut tl, 0, 60, "walk");
    let r = tl
        .apply(Edit::SplitAt {
            ids: Some(vec![a]),
            frame: 20,
        })
        .unwrap();
    assert_eq!(r.created.len(), 1);
    let b = r.created[0];
    assert_eq!(span(&tl, a), (0, 20));
    assert_eq!(span(&tl, b), (20, 60));
    let (_, ClipRef::Text(bc)) = tl.clip(b).unwrap() else {
        panic!("text")
    };
    assert_eq!(bc.prompt, "walk");
    // Too close to an edge: both parts must be MIN_CLIP_FRAMES long.
    assert_eq!(
        tl.apply(Edit::SplitAt {
            ids: Some(vec![a]),
            frame: 2
        }),
        Err(EditError::CannotSplit { id: a, frame: 2 })
    );
}

#[test]
fn split_under_playhead_cuts_every_lane() {
    let mut tl = Timeline::new(100);
    text(&mut tl, 0, 100, "walk");
    style(&mut tl, LaneId::Style, 0, 50, "elderly");
    style(&mut tl, LaneId::Part(BodyPart::LeftArm), 30, 70, "active");
    style(&mut tl, LaneId::Part(BodyPart::Legs), 60, 90, "normal");
    let r = tl
        .apply(Edit::SplitAt {
            ids: None,
            frame: 40,
        })
        .unwrap();
    assert_eq!(r.created.len(), 3, "text, style and left arm are under 40");
    assert_eq!(tl.part_lane(BodyPart::Legs).clips.len(), 1);
    assert_eq!(tl.style_track().clips.len(), 2);
    assert_eq!(
        tl.apply(Edit::SplitAt {
            ids: None,
            frame: 98
        }),
        Err(EditError::NothingToSplit(98))
    );
}

#[test]
fn duplicate_goes_after_the_originals_in_the_first_free_place() {
    let mut tl = Timeline::new(200);
    let a = text(&mut tl, 0, 20, "a");
    let b = text(&mut tl, 20, 30, "b");
    let c = text(&mut tl, 40, 50, "c");
    // Group [0, 30) copies to the first offset >= 30 where both fit: 30 would hit c at 40, so after c.
    let r = tl.apply(Edit::Duplicate { ids: vec![a, b] }).unwrap();
    let (a2, b2) = (r.created[0], r.created[1]);
    assert_eq!(span(&tl, a2), (50, 70));
    assert_eq!(span(&tl, b2), (70, 80));
    assert_eq!(span(&tl, c), (40, 50));
    // A copy that cannot fit anywhere is refused.
    let mut small = Timeline::new(30);
    let x = text(&mut small, 0, 20, "x");
    assert!(matches!(
        small.apply(Edit::Duplicate { ids: vec![x] }),
        Err(EditError::NoRoom { .. })
    ));
}

#[test]
fn paste_puts_copies_on_their_lanes_at_the_playhead_or_refuses() {
    let mut tl = Timeline::new(300);
    tl.set_project_dir(Some(PathBuf::from("/projects/shot")));
    let a = text(&mut tl, 10, 40, "a");
    let s = style(&mut tl, LaneId::Part(BodyPart::Legs), 20, 60, "legs.bvh");
    let copied = tl.copy_clips(&[s, a]);
    assert_eq!(copied.len(), 2);
    let before = tl.clone();
    let r = tl
        .apply(Edit::Paste {
            clips: copied.clone(),
            at: 100,
        })
        .unwrap();
    assert_eq!(r.created.len(), 2);
    // The earliest copy starts at the playhead; the group keeps its shape and lanes.
    let (l0, c0) = tl.clip(r.created[0]).unwrap();
    let (l1, c1) = tl.clip(r.created[1]).unwrap();
    assert_eq!((l0, c0.start(), c0.end()), (LaneId::Text(0), 100, 130));
    assert_eq!(
        (l1, c1.start(), c1.end()),
        (LaneId::Part(BodyPart::Legs), 110, 150)
    );
    if let (ClipRef::Style(orig), ClipRef::Style(copy)) = (before.clip(s).unwrap().1, c1) {
        assert_eq!(
            before.resolve_reference(&orig.reference),
            tl.resolve_reference(&copy.reference)
        );
    } else {
        panic!("a style clip");
    }
    // Onto the originals, or past the end: refused, nothing changes.
    let now = tl.clone();
    for at in [20, 290] {
        assert!(matches!(
            tl.apply(Edit::Paste {
                clips: copied.clone(),
                at
            }),
            Err(EditError::NoRoom { .. })
        ));
        assert_eq!(tl, now);
    }
    // Into another document: the reference still names the same file.
    let mut other = Timeline::new(300);
    other.set_project_dir(Some(PathBuf::from("/elsewhere")));
    let r = other
        .apply(Edit::Paste {
            clips: copied,
            at: 0,
        })
        .unwrap();
    let (_, c) = other.clip(r.created[1]).unwrap();
    if let (ClipRef::Style(orig), ClipRef::Style(copy)) = (before.clip(s).unwrap().1, c) {
        // Stored relative to the other project ("../projects/shot/…"): the same file.
        assert_eq!(
            lexical(&before.resolve_reference(&orig.reference)),
            lexical(&other.resolve_reference(&copy.reference))
        );
    } else {
        panic!("a style clip");
    }
}

#[test]
fn move_clamps_against_neighbours_and_edges() {
    let mut tl = Timeline::new(100);
    let a = text(&mut tl, 0, 10, "a");
    let b = text(&mut tl, 20, 30, "b");
    let c = text(&mut tl, 50, 60, "c");
    let r = tl
        .apply(Edit::Move {
            ids: vec![b],
            delta: 100,
        })
        .unwrap();
    assert_eq!(r.delta, 20);
    assert_eq!(span(&tl, b), (40, 50));
    // Group a + c moves together; c is stopped by the end, a by b? a can go to 40-10=30; c to 100-60=40.
    let r = tl
        .apply(Edit::Move {
            ids: vec![a, c],
            delta: 35,
        })
        .unwrap();
    assert_eq!(r.delta, 30);
    assert_eq!(span(&tl, a), (30, 40));
    assert_eq!(span(&tl, c), (80, 90));
    // Left edge.
    let r = tl
        .apply(Edit::Move {
            ids: vec![a],
            delta: -1000,
        })
        .unwrap();
    assert_eq!(span(&tl, a), (0, 10));
    assert_eq!(r.delta, -30);
    // Against a wall: valid, unchanged.
    let r = tl
        .apply(Edit::Move {
            ids: vec![a],
            delta: -5,
        })
        .unwrap();
    assert!(!r.changed);
}

#[test]
fn move_with_snapping() {
    let mut tl = Timeline::new(200);
    let a = text(&mut tl, 0, 30, "a");
    let b = text(&mut tl, 100, 130, "b");
    let snap_cfg = SnapSettings {
        enabled: true,
        threshold: 5,
        grid: 0,
    };
    let targets = tl.snap_targets(&[b], Some(77));
    assert!(targets.contains(&30) && targets.contains(&77) && !targets.contains(&100));
    // Dragging b left by 67 puts its start at 33: within 5 of a's end (30), and its end at 63.
    let edges = tl.clip_edges(&[b]);
    let d = snap_cfg.snap_delta(&edges, -67, &targets);
    assert_eq!(d, -70);
    tl.apply(Edit::Move {
        ids: vec![b],
        delta: d,
    })
    .unwrap();
    assert_eq!(span(&tl, b), (30, 60));
    // Snap a resize edge to the playhead.
    let f = snap_cfg.snap(75, &tl.snap_targets(&[], Some(77)));
    assert_eq!(f, 77);
    // Disabled: unchanged; out of range: unchanged.
    let off = SnapSettings {
        enabled: false,
        ..snap_cfg
    };
    assert_eq!(off.snap(75, &[77]), 75);
    assert_eq!(snap(60, &[77], 5), 60);
    // Ties go to the smaller target whatever the order.
    assert_eq!(snap(50, &[54, 46], 5), 46);
    assert_eq!(snap(50, &[46, 54], 5), 46);
    // With the seconds grid (30 fps): 58 lands on 60, a drag of a group by 28 moves its edge at 0 to
    // 30 (the nearest grid line to 28), and far from any line nothing moves.
    let grid = SnapSettings {
        grid: 30,
        ..snap_cfg
    };
    assert_eq!(grid.snap(58, &[]), 60);
    assert_eq!(grid.snap(45, &[]), 45);
    assert_eq!(grid.snap_delta(&[0, 30], 28, &[]), 30);
    assert_eq!(snap_cfg.snap(58, &[]), 58, "no grid, no target: unchanged");
    let _ = a;
}

#[test]
fn resize_from_either_edge() {
    let mut tl = Timeline::new(100);
    let a = text(&mut tl, 10, 20, "a");
    let b = text(&mut tl, 40, 60, "b");
    tl.apply(Edit::ResizeStart { id: b, new: 5 }).unwrap();
    assert_eq!(span(&tl, b), (20, 60), "stops at a's end");
    tl.apply(Edit::ResizeStart { id: b, new: 59 }).unwrap();
    assert_eq!(span(&tl, b), (56, 60), "keeps MIN_CLIP_FRAMES");
    tl.apply(Edit::ResizeEnd { id: a, new: 90 }).unwrap();
    assert_eq!(span(&tl, a), (10, 56), "stops at b's start");
    tl.apply(Edit::ResizeEnd { id: a, new: -3 }).unwrap();
    assert_eq!(span(&tl, a), (10, 10 + MIN_CLIP_FRAMES));
    tl.apply(Edit::ResizeEnd { id: b, new: 1000 }).unwrap();
    assert_eq!(span(&tl, b), (56, 100), "stops at the end");
    tl.apply(Edit::ResizeStart { id: a, new: -50 }).unwrap();
    assert_eq!(span(&tl, a), (0, 14), "stops at 0");
}

#[test]
fn multi_select_delete_is_atomic() {
    let mut tl = Timeline::new(100);
    let a = text(&mut tl, 0, 10, "a");
    let b = style(&mut tl, LaneId::Style, 0, 50, "elderly");
    let c = style(&mut tl, LaneId::Part(BodyPart::Root), 0, 50, "normal");
    let before = tl.clone();
    assert_eq!(
        tl.apply(Edit::Delete {
            ids: vec![a, ClipId(999)]
        }),
        Err(EditError::UnknownClip(ClipId(999)))
    );
    assert_eq!(tl, before);
    let r = tl.apply(Edit::Delete { ids: vec![a, c] }).unwrap();
    assert_eq!(r.removed, vec![a, c]);
    assert_eq!(tl.clip_ids(), vec![b]);
}

#[test]
fn move_to_lane_checks_kind_and_room() {
    let mut tl = Timeline::new(100);
    let t = text(&mut tl, 0, 10, "a");
    let s = style(&mut tl, LaneId::Style, 0, 50, "elderly");
    let p = style(&mut tl, LaneId::Part(BodyPart::LeftArm), 40, 60, "active");
    assert!(matches!(
        tl.apply(Edit::MoveToLane {
            ids: vec![t],
            lane: LaneId::Style
        }),
        Err(EditError::WrongLane { .. })
    ));
    assert!(matches!(
        tl.apply(Edit::MoveToLane {
            ids: vec![s],
            lane: LaneId::Part(BodyPart::LeftArm)
        }),
        Err(EditError::NoRoom { .. })
    ));
    tl.apply(Edit::MoveToLane {
        ids: vec![s],
        lane: LaneId::Part(BodyPart::RightArm),
    })
    .unwrap();
    assert_eq!(tl.clip(s).unwrap().0, LaneId::Part(BodyPart::RightArm));
    assert_eq!(tl.clip(p).unwrap().0, LaneId::Part(BodyPart::LeftArm));
}

#[test]
fn set_length_trims_and_drops() {
    let mut tl = Timeline::new(100);
    let a = text(&mut tl, 0, 50, "a");
    let b = text(&mut tl, 50, 90, "b");
    let c = text(&mut tl, 90, 100, "c");
    tl.apply(Edit::SetLoop {
        region: Some((80, 100)),
    })
    .unwrap();
    let r = tl.apply(Edit::SetLength { frames: 52 }).unwrap();
    assert_eq!(span(&tl, a), (0, 50));
    assert!(tl.clip(b).is_none() && tl.clip(c).is_none());
    assert_eq!(r.removed, vec![b, c]);
    assert_eq!(tl.loop_region(), None);
}

#[test]
fn mute_and_solo_in_compile() {
    let mut tl = Timeline::new(100);
    text(&mut tl, 0, 100, "walk");
    tl.apply(Edit::AddTextTrack {
        name: "over".into(),
    })
    .unwrap();
    tl.apply(Edit::AddTextClip {
        track: 1,
        start: 40,
        end: 60,
        prompt: "wave".into(),
    })
    .unwrap();
    style(&mut tl, LaneId::Style, 0, 100, "elderly");
    style(&mut tl, LaneId::Part(BodyPart::LeftArm), 20, 40, "active");

    // Track 0 is on top: its clip hides track 1 everywhere.
    let c = tl.compile();
    assert_eq!(c.text.len(), 1);
    assert_eq!(c.text[0].prompt, "walk");
    // Per part: the lane wins where it has a clip, the whole body elsewhere.
    assert_eq!(
        c.style_at(BodyPart::LeftArm, 30).unwrap().reference,
        PathBuf::from("styles/active.bvh")
    );
    assert_eq!(
        c.style_at(BodyPart::LeftArm, 50).unwrap().reference,
        PathBuf::from("styles/elderly.bvh")
    );
    assert_eq!(
        c.style_at(BodyPart::Legs, 30).unwrap().reference,
        PathBuf::from("styles/elderly.bvh")
    );

    // Mute track 0: track 1 shows through.
    tl.apply(Edit::SetMute {
        lane: LaneId::Text(0),
        muted: true,
    })
    .unwrap();
    let c = tl.compile();
    assert_eq!(
        c.text,
        vec![TextInterval {
            start: 40,
            end: 60,
            prompt: "wave".into(),
            blend_in: 0,
        }]
    );
    // Solo the left arm lane: whole-body style is silenced; text is another group and stays.
    tl.apply(Edit::SetSolo {
        lane: LaneId::Part(BodyPart::LeftArm),
        solo: true,
    })
    .unwrap();
    let c = tl.compile();
    assert!(c.style.is_empty());
    assert_eq!(c.part(BodyPart::LeftArm).len(), 1);
    assert!(c.style_at(BodyPart::Legs, 30).is_none());
    assert_eq!(c.text.len(), 1);
    // Mute wins over solo.
    tl.apply(Edit::SetMute {
        lane: LaneId::Part(BodyPart::LeftArm),
        muted: true,
    })
    .unwrap();
    let c = tl.compile();
    assert!(c.part(BodyPart::LeftArm).is_empty() && c.style.is_empty());
}

#[test]
fn higher_text_track_splits_lower_clip_into_visible_pieces() {
    let mut tl = Timeline::new(100);
    tl.apply(Edit::AddTextTrack { name: "b".into() }).unwrap();
    text(&mut tl, 40, 60, "wave");
    tl.apply(Edit::AddTextClip {
        track: 1,
        start: 0,
        end: 100,
        prompt: "walk".into(),
    })
    .unwrap();
    let got: Vec<_> = tl
        .compile()
        .text
        .iter()
        .map(|t| (t.start, t.end, t.prompt.clone()))
        .collect();
    assert_eq!(
        got,
        vec![
            (0, 40, "walk".into()),
            (40, 60, "wave".into()),
            (60, 100, "walk".into())
        ]
    );
}

#[test]
fn changed_range_covers_exactly_the_edit() {
    let mut tl = Timeline::demo();
    let old = tl.compile();
    assert_eq!(changed_range(&old, &tl.compile()), None);
    // Moving the arm clip [100, 300) by +20 changes [100, 120) and [300, 320).
    let arm = tl.part_lane(BodyPart::LeftArm).clips[0].id;
    tl.apply(Edit::Move {
        ids: vec![arm],
        delta: 20,
    })
    .unwrap();
    assert_eq!(changed_range(&old, &tl.compile()), Some(100..320));
    // A split changes nothing the model sees.
    let old = tl.compile();
    tl.apply(Edit::SplitAt {
        ids: None,
        frame: 250,
    })
    .unwrap();
    assert_eq!(changed_range(&old, &tl.compile()), None);
    // Changing a prompt changes its interval.
    let old = tl.compile();
    let first = tl.text_tracks()[0].clips[0].id;
    tl.apply(Edit::SetPrompt {
        id: first,
        prompt: "a person runs".into(),
    })
    .unwrap();
    assert_eq!(changed_range(&old, &tl.compile()), Some(0..200));
    // Strength too.
    let old = tl.compile();
    // After the split the second style is two clips; select both.
    let ids: Vec<ClipId> = tl.style_track().clips[1..].iter().map(|c| c.id).collect();
    assert_eq!(ids.len(), 2);
    tl.apply(Edit::SetStrength { ids, strength: 0.5 }).unwrap();
    assert_eq!(changed_range(&old, &tl.compile()), Some(200..400));
    // Growing the timeline: the new frames changed.
    let old = tl.compile();
    tl.apply(Edit::SetLength { frames: 450 }).unwrap();
    assert_eq!(changed_range(&old, &tl.compile()), Some(400..450));
}

#[test]
fn undo_redo_and_gestures() {
    let mut ed = Editor::new(Timeline::new(100));
    let start = ed.timeline().clone();
    let a = ed
        .apply(Edit::AddTextClip {
            track: 0,
            start: 0,
            end: 20,
            prompt: "a".into(),
        })
        .unwrap()
        .created[0];
    let after_add = ed.timeline().clone();
    assert!(ed.is_dirty());

    // A drag of many small moves is one undo step.
    ed.begin_gesture();
    for _ in 0..10 {
        ed.apply(Edit::Move {
            ids: vec![a],
            delta: 3,
        })
        .unwrap();
    }
    assert!(ed.end_gesture());
    assert_eq!(span(ed.timeline(), a), (30, 50));
    assert!(ed.undo());
    assert_eq!(*ed.timeline(), after_add);

    // update_gesture sends the total delta; hitting the wall and coming back does not drift.
    ed.update_gesture(Edit::Move {
        ids: vec![a],
        delta: 500,
    })
    .unwrap();
    assert_eq!(span(ed.timeline(), a), (80, 100));
    ed.update_gesture(Edit::Move {
        ids: vec![a],
        delta: 10,
    })
    .unwrap();
    assert_eq!(span(ed.timeline(), a), (10, 30));
    ed.end_gesture();
    let moved = ed.timeline().clone();
    assert!(ed.undo());
    assert_eq!(*ed.timeline(), after_add);
    assert!(ed.undo());
    assert_eq!(*ed.timeline(), start);
    assert!(!ed.undo());
    assert!(!ed.is_dirty(), "back at the saved state");
    assert!(ed.redo() && ed.redo());
    assert_eq!(*ed.timeline(), moved);
    assert!(!ed.redo());

    // A new edit clears redo.
    ed.undo();
    ed.apply(Edit::SetLength { frames: 80 }).unwrap();
    assert!(!ed.can_redo());

    // Cancel restores the start and makes no step.
    let before = ed.timeline().clone();
    ed.update_gesture(Edit::Delete { ids: vec![a] }).unwrap();
    ed.cancel_gesture();
    assert_eq!(*ed.timeline(), before);
    // A gesture that changes nothing makes no step.
    ed.begin_gesture();
    assert!(!ed.end_gesture());
}

#[test]
fn history_is_bounded_and_ids_never_reused() {
    let mut ed = Editor::new(Timeline::new(1000));
    ed.set_history_limit(5);
    for i in 0..10 {
        ed.apply(Edit::AddTextClip {
            track: 0,
            start: i * 10,
            end: i * 10 + 10,
            prompt: format!("{i}"),
        })
        .unwrap();
    }
    let mut n = 0;
    while ed.undo() {
        n += 1;
    }
    assert_eq!(n, 5);
    assert_eq!(ed.timeline().text_tracks()[0].clips.len(), 5);
    let max_old = ClipId(10);
    let id = ed
        .apply(Edit::AddTextClip {
            track: 0,
            start: 900,
            end: 910,
            prompt: "new".into(),
        })
        .unwrap()
        .created[0];
    assert!(id > max_old, "an id undone away is not handed out again");
}

#[test]
fn view_state_follows_the_document() {
    let mut tl = Timeline::demo();
    let mut view = TimelineView {
        playhead: 250,
        ..Default::default()
    };
    let r = tl
        .apply(Edit::SplitAt {
            ids: None,
            frame: view.playhead,
        })
        .unwrap();
    view.select_created(&r);
    assert_eq!(view.selection.len(), 3);
    let r = tl
        .apply(Edit::Delete {
            ids: view.selected(),
        })
        .unwrap();
    view.select_created(&r);
    assert!(view.selection.is_empty());
    tl.apply(Edit::SetLoop {
        region: Some((100, 120)),
    })
    .unwrap();
    view.playhead = 118;
    view.advance(&tl, 5);
    assert_eq!(view.playhead, 103);
    view.playhead = 5000;
    view.sync(&tl);
    assert_eq!(view.playhead, 399);
}

#[test]
fn demo_has_two_prompts_two_styles_one_arm_lane() {
    let tl = Timeline::demo();
    assert_eq!(tl.check(), Ok(()));
    assert_eq!(tl.text_tracks()[0].clips.len(), 2);
    assert_eq!(tl.style_track().clips.len(), 2);
    assert_eq!(tl.part_lane(BodyPart::LeftArm).clips.len(), 1);
    for c in &tl.style_track().clips {
        let s = c.reference.to_str().unwrap();
        assert!(
            s.starts_with("assets/styles/") && s.ends_with(".bvh"),
            "{s}"
        );
    }
}

#[test]
fn locks_merge_split_survive_saving_and_follow_the_length() {
    let mut tl = Timeline::new(300);
    let lock = |tl: &mut Timeline, start, end, locked| {
        tl.apply(Edit::SetLock { start, end, locked }).unwrap();
    };
    lock(&mut tl, 50, 100, true);
    lock(&mut tl, 90, 150, true);
    assert_eq!(tl.locks(), &[(50, 150)], "overlapping locks merge");
    lock(&mut tl, 100, 110, false);
    assert_eq!(tl.locks(), &[(50, 100), (110, 150)], "an unlock cuts");
    assert!(tl
        .apply(Edit::SetLock {
            start: 20,
            end: 20,
            locked: true
        })
        .is_err());

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("locks.json");
    flexmogen::timeline::project::save(&p, &tl).unwrap();
    let back = flexmogen::timeline::project::load(&p).unwrap();
    assert_eq!(back.locks(), tl.locks());

    tl.apply(Edit::SetLength { frames: 120 }).unwrap();
    assert_eq!(tl.locks(), &[(50, 100), (110, 120)]);
    // A broken lock in a file is an error naming it.
    let bad = r#"{"version": 1, "frames": 100, "locks": [[80, 120]]}"#;
    let e = flexmogen::timeline::project::from_json(bad, &p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("locked range [80, 120)"), "{e}");
}

#[test]
fn a_blend_is_an_edit_that_compiles_and_saves() {
    let mut tl = Timeline::demo();
    let id = tl.text_tracks()[0].clips[1].id;
    tl.apply(Edit::SetBlend { id, frames: 40 }).unwrap();
    let c = tl.compile();
    assert_eq!(c.text[1].blend_in, 40);
    assert_eq!(c.text[0].blend_in, 0);
    tl.apply(Edit::SetBlend {
        id,
        frames: 100_000,
    })
    .unwrap();
    assert_eq!(tl.compile().text[1].blend_in, MAX_BLEND, "clamped");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("blend.json");
    tl.set_project_dir(Some(dir.path().into()));
    flexmogen::timeline::project::save(&p, &tl).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("\"blend\": 300"), "{text}");
    let back = flexmogen::timeline::project::load(&p).unwrap();
    assert_eq!(back.compile().text[1].blend_in, MAX_BLEND);
    // The job's Score input carries it.
    assert_eq!(back.compile().score_input().text[1].blend_in, 300);
}

#[test]
fn markers_add_rename_move_remove_and_undo() {
    let mut ed = Editor::new(Timeline::new(100));
    let start = ed.timeline().clone();
    let add = |ed: &mut Editor, frame: u32, name: &str| {
        ed.apply(Edit::AddMarker {
            frame,
            name: name.into(),
        })
    };
    add(&mut ed, 60, "turn").unwrap();
    add(&mut ed, 20, "  contact  ").unwrap();
    add(&mut ed, 100, "").unwrap();
    let names: Vec<(u32, &str)> = ed
        .timeline()
        .markers()
        .iter()
        .map(|m| (m.frame, m.name.as_str()))
        .collect();
    // Sorted by frame, names trimmed, a blank name given one.
    assert_eq!(names, [(20, "contact"), (60, "turn"), (100, "Marker")]);
    assert_eq!(add(&mut ed, 60, "again"), Err(EditError::MarkerThere(60)));
    assert!(add(&mut ed, 101, "past").is_err());
    ed.apply(Edit::RenameMarker {
        frame: 60,
        name: "turn left".into(),
    })
    .unwrap();
    ed.apply(Edit::MoveMarker { from: 60, to: 10 }).unwrap();
    assert_eq!(ed.timeline().markers()[0].frame, 10);
    assert_eq!(ed.timeline().markers()[0].name, "turn left");
    assert_eq!(
        ed.apply(Edit::MoveMarker { from: 10, to: 20 }),
        Err(EditError::MarkerThere(20))
    );
    assert_eq!(
        ed.apply(Edit::RemoveMarker { frame: 11 }),
        Err(EditError::NoMarker(11))
    );
    assert_eq!(ed.timeline().marker_after(20).map(|m| m.frame), Some(100));
    assert_eq!(ed.timeline().marker_before(20).map(|m| m.frame), Some(10));
    // Shortening the project drops the markers past the new end; undo brings them back.
    let before = ed.timeline().clone();
    ed.apply(Edit::SetLength { frames: 50 }).unwrap();
    assert_eq!(ed.timeline().markers().len(), 2);
    assert!(ed.undo());
    assert_eq!(*ed.timeline(), before);
    ed.apply(Edit::RemoveMarker { frame: 100 }).unwrap();
    // Markers are snap targets.
    assert!(ed.timeline().snap_targets(&[], None).contains(&10));
    while ed.undo() {}
    assert_eq!(*ed.timeline(), start);
}

#[test]
fn markers_round_trip_through_the_project_file_and_bad_ones_are_named() {
    use flexmogen::timeline::project;
    use std::path::Path;
    let mut tl = Timeline::new(90);
    for (frame, name) in [(0, "start"), (45, "jump \"high\"")] {
        tl.apply(Edit::AddMarker {
            frame,
            name: name.into(),
        })
        .unwrap();
    }
    let p = Path::new("/p/m.json");
    let json = project::to_json(&tl, p);
    assert!(json.contains("\"markers\""));
    let back = project::from_json(&json, p).unwrap();
    assert_eq!(back.markers(), tl.markers());
    // A project without markers writes no field, so files stay as they were.
    assert!(!project::to_json(&Timeline::new(90), p).contains("markers"));
    for (bad, says) in [
        (r#"[{"frame": 95, "name": "x"}]"#, "not inside"),
        (
            r#"[{"frame": 40, "name": "b"}, {"frame": 10, "name": "a"}]"#,
            "frame order",
        ),
        (r#"[{"frame": 10}]"#, "name"),
    ] {
        let text = format!(r#"{{"version": 1, "frames": 90, "markers": {bad}}}"#);
        let err = project::from_json(&text, p).unwrap_err().to_string();
        assert!(err.contains(says) && err.contains("m.json"), "{bad}: {err}");
    }
}
