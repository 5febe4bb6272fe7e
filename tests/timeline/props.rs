//! Property tests: random edit sequences keep the invariants, undo/redo are exact, compile is
//! deterministic, changed_range is tight and sound, and save → load round-trips.

use std::path::{Path, PathBuf};

use flexmogen::inference::SamplerSettings;
use flexmogen::timeline::project;
use flexmogen::timeline::*;
use proptest::prelude::*;

const STYLES: [&str; 7] = [
    "active",
    "elderly",
    "exhausted",
    "feminine",
    "masculine",
    "normal",
    "youthful",
];

/// Edits in terms of picks (indices into whatever exists when they run), so every sequence is
/// meaningful whatever came before it.
#[derive(Clone, Debug)]
enum Op {
    AddText {
        track: u8,
        start: i16,
        len: i16,
    },
    AddStyle {
        lane: u8,
        start: i16,
        len: i16,
        style: u8,
        abs: bool,
    },
    Move {
        picks: Vec<u8>,
        delta: i16,
    },
    ResizeStart {
        pick: u8,
        new: i16,
    },
    ResizeEnd {
        pick: u8,
        new: i16,
    },
    Split {
        picks: Option<Vec<u8>>,
        frame: u16,
    },
    Duplicate {
        picks: Vec<u8>,
    },
    Delete {
        picks: Vec<u8>,
    },
    SetPrompt {
        pick: u8,
        n: u8,
    },
    SetStrength {
        picks: Vec<u8>,
        s: u8,
    },
    SetReference {
        picks: Vec<u8>,
        style: u8,
    },
    MoveToLane {
        picks: Vec<u8>,
        lane: u8,
    },
    Mute {
        lane: u8,
        on: bool,
    },
    Solo {
        lane: u8,
        on: bool,
    },
    AddTrack,
    RemoveTrack {
        index: u8,
    },
    SetLoop {
        a: u16,
        b: u16,
        clear: bool,
    },
    SetLength {
        frames: u16,
    },
    SetSampler {
        steps: u16,
        seed: u8,
    },
    /// A drag sending the total delta each frame (update_gesture).
    Drag {
        picks: Vec<u8>,
        totals: Vec<i16>,
    },
    /// A drag sending increments (apply inside a gesture).
    Nudge {
        picks: Vec<u8>,
        steps: Vec<i8>,
    },
    Undo,
    Redo,
    /// An id that does not exist: must fail and change nothing.
    Ghost,
}

fn picks() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 1..4)
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => (any::<u8>(), -20i16..220, -10i16..120).prop_map(|(track, start, len)| Op::AddText { track, start, len }),
        3 => (any::<u8>(), -20i16..220, -10i16..120, any::<u8>(), any::<bool>())
            .prop_map(|(lane, start, len, style, abs)| Op::AddStyle { lane, start, len, style, abs }),
        3 => (picks(), -150i16..150).prop_map(|(picks, delta)| Op::Move { picks, delta }),
        2 => (any::<u8>(), -20i16..220).prop_map(|(pick, new)| Op::ResizeStart { pick, new }),
        2 => (any::<u8>(), -20i16..220).prop_map(|(pick, new)| Op::ResizeEnd { pick, new }),
        2 => (prop::option::of(picks()), 0u16..220).prop_map(|(picks, frame)| Op::Split { picks, frame }),
        2 => picks().prop_map(|picks| Op::Duplicate { picks }),
        2 => picks().prop_map(|picks| Op::Delete { picks }),
        1 => (any::<u8>(), any::<u8>()).prop_map(|(pick, n)| Op::SetPrompt { pick, n }),
        1 => (picks(), any::<u8>()).prop_map(|(picks, s)| Op::SetStrength { picks, s }),
        1 => (picks(), any::<u8>()).prop_map(|(picks, style)| Op::SetReference { picks, style }),
        2 => (picks(), any::<u8>()).prop_map(|(picks, lane)| Op::MoveToLane { picks, lane }),
        1 => (any::<u8>(), any::<bool>()).prop_map(|(lane, on)| Op::Mute { lane, on }),
        1 => (any::<u8>(), any::<bool>()).prop_map(|(lane, on)| Op::Solo { lane, on }),
        1 => Just(Op::AddTrack),
        1 => any::<u8>().prop_map(|index| Op::RemoveTrack { index }),
        1 => (0u16..220, 0u16..220, any::<bool>()).prop_map(|(a, b, clear)| Op::SetLoop { a, b, clear }),
        1 => (0u16..260).prop_map(|frames| Op::SetLength { frames }),
        1 => (0u16..1100, any::<u8>()).prop_map(|(steps, seed)| Op::SetSampler { steps, seed }),
        2 => (picks(), prop::collection::vec(-150i16..150, 1..6)).prop_map(|(picks, totals)| Op::Drag { picks, totals }),
        2 => (picks(), prop::collection::vec(-30i8..30, 1..6)).prop_map(|(picks, steps)| Op::Nudge { picks, steps }),
        2 => Just(Op::Undo),
        1 => Just(Op::Redo),
        1 => Just(Op::Ghost),
    ]
}

fn project_dir() -> PathBuf {
    std::path::absolute(std::env::temp_dir().join("flexmogen-prop-project")).unwrap()
}

fn base(frames: u32, demo: bool) -> Timeline {
    let mut t = if demo {
        Timeline::demo()
    } else {
        Timeline::new(frames)
    };
    t.set_project_dir(Some(project_dir()));
    t
}

fn lane_of(t: &Timeline, n: u8) -> LaneId {
    let lanes = t.lanes();
    // One past the end: a lane that does not exist, to exercise the error path.
    let i = n as usize % (lanes.len() + 1);
    lanes.get(i).copied().unwrap_or(LaneId::Text(99))
}

fn style_lane_of(n: u8) -> LaneId {
    match n % 6 {
        0 => LaneId::Style,
        i => LaneId::Part(BodyPart::ALL[i as usize - 1]),
    }
}

fn pick(t: &Timeline, n: u8) -> ClipId {
    let ids = t.clip_ids();
    if ids.is_empty() {
        ClipId(u64::MAX)
    } else {
        ids[n as usize % ids.len()]
    }
}

fn pick_all(t: &Timeline, ns: &[u8]) -> Vec<ClipId> {
    ns.iter().map(|&n| pick(t, n)).collect()
}

fn reference(style: u8, abs: bool) -> PathBuf {
    let rel = PathBuf::from(format!("styles/{}.bvh", STYLES[style as usize % 7]));
    if abs {
        project_dir().join(rel)
    } else {
        rel
    }
}

fn edit_for(t: &Timeline, op: &Op) -> Option<Edit> {
    Some(match op {
        Op::AddText { track, start, len } => Edit::AddTextClip {
            track: *track as usize % (t.text_tracks().len() + 1),
            start: (*start).into(),
            end: i64::from(*start) + i64::from(*len),
            prompt: format!("prompt {start}"),
        },
        Op::AddStyle {
            lane,
            start,
            len,
            style,
            abs,
        } => Edit::AddStyleClip {
            lane: style_lane_of(*lane),
            start: (*start).into(),
            end: i64::from(*start) + i64::from(*len),
            reference: reference(*style, *abs),
            strength: 1.0,
        },
        Op::Move { picks, delta } => Edit::Move {
            ids: pick_all(t, picks),
            delta: (*delta).into(),
        },
        Op::ResizeStart { pick: p, new } => Edit::ResizeStart {
            id: pick(t, *p),
            new: (*new).into(),
        },
        Op::ResizeEnd { pick: p, new } => Edit::ResizeEnd {
            id: pick(t, *p),
            new: (*new).into(),
        },
        Op::Split { picks, frame } => Edit::SplitAt {
            ids: picks.as_ref().map(|p| pick_all(t, p)),
            frame: (*frame).into(),
        },
        Op::Duplicate { picks } => Edit::Duplicate {
            ids: pick_all(t, picks),
        },
        Op::Delete { picks } => Edit::Delete {
            ids: pick_all(t, picks),
        },
        Op::SetPrompt { pick: p, n } => Edit::SetPrompt {
            id: pick(t, *p),
            prompt: format!("edited {n}"),
        },
        Op::SetStrength { picks, s } => Edit::SetStrength {
            ids: pick_all(t, picks),
            strength: f32::from(*s) / 100.0,
        },
        Op::SetReference { picks, style } => Edit::SetReference {
            ids: pick_all(t, picks),
            reference: reference(*style, style % 2 == 0),
        },
        Op::MoveToLane { picks, lane } => Edit::MoveToLane {
            ids: pick_all(t, picks),
            lane: lane_of(t, *lane),
        },
        Op::Mute { lane, on } => Edit::SetMute {
            lane: lane_of(t, *lane),
            muted: *on,
        },
        Op::Solo { lane, on } => Edit::SetSolo {
            lane: lane_of(t, *lane),
            solo: *on,
        },
        Op::AddTrack => Edit::AddTextTrack {
            name: "extra".into(),
        },
        Op::RemoveTrack { index } => Edit::RemoveTextTrack {
            index: *index as usize % (t.text_tracks().len() + 1),
        },
        Op::SetLoop { a, b, clear } => Edit::SetLoop {
            region: (!clear).then_some(((*a).into(), (*b).into())),
        },
        Op::SetLength { frames } => Edit::SetLength {
            frames: (*frames).into(),
        },
        Op::SetSampler { steps, seed } => Edit::SetSampler(SamplerSettings {
            steps: (*steps).into(),
            w_content: 2.0,
            w_style: 1.0,
            seed: (*seed).into(),
            foot_lock: seed % 2 == 0,
            manner_weight: f32::from(*steps % 3) * 0.5,
        }),
        Op::Ghost => Edit::Delete {
            ids: vec![ClipId(u64::MAX - 1)],
        },
        Op::Drag { .. } | Op::Nudge { .. } | Op::Undo | Op::Redo => return None,
    })
}

/// Run one op through the editor, checking atomicity and one-step-per-gesture on the way.
fn run(ed: &mut Editor, op: &Op) -> Result<(), TestCaseError> {
    let before = ed.timeline().clone();
    match op {
        Op::Undo => {
            ed.undo();
        }
        Op::Redo => {
            ed.redo();
        }
        Op::Drag { picks, totals } => {
            let ids = pick_all(&before, picks);
            ed.begin_gesture();
            for &d in totals {
                let _ = ed.update_gesture(Edit::Move {
                    ids: ids.clone(),
                    delta: d.into(),
                });
            }
            let changed = ed.end_gesture();
            prop_assert_eq!(changed, *ed.timeline() != before);
            if changed {
                let after = ed.timeline().clone();
                prop_assert!(ed.undo());
                prop_assert_eq!(ed.timeline(), &before, "a drag is one undo step");
                prop_assert!(ed.redo());
                prop_assert_eq!(ed.timeline(), &after);
            }
        }
        Op::Nudge { picks, steps } => {
            let ids = pick_all(&before, picks);
            ed.begin_gesture();
            for &d in steps {
                let _ = ed.apply(Edit::Move {
                    ids: ids.clone(),
                    delta: d.into(),
                });
            }
            if ed.end_gesture() {
                let after = ed.timeline().clone();
                prop_assert!(ed.undo());
                prop_assert_eq!(ed.timeline(), &before, "a nudge gesture is one undo step");
                prop_assert!(ed.redo());
                prop_assert_eq!(ed.timeline(), &after);
            }
        }
        op => {
            let edit = edit_for(&before, op).expect("plain edit");
            match ed.apply(edit) {
                Ok(a) => prop_assert_eq!(a.changed, *ed.timeline() != before),
                Err(_) => prop_assert_eq!(ed.timeline(), &before, "failed edits change nothing"),
            }
        }
    }
    let t = ed.timeline();
    prop_assert_eq!(t.check(), Ok(()));
    Ok(())
}

/// Prompt, and per part the reference and strength.
type Conditions = (Option<String>, Vec<Option<(PathBuf, f32)>>);

/// The conditions of one frame, through the public API.
fn conditions(c: &CompiledTimeline, f: u32) -> Option<Conditions> {
    (f < c.frames).then(|| {
        (
            c.text_at(f).map(|t| t.prompt.clone()),
            BodyPart::ALL
                .iter()
                .map(|&p| c.style_at(p, f).map(|s| (s.reference.clone(), s.strength)))
                .collect(),
        )
    })
}

fn check_compiled(c: &CompiledTimeline) -> Result<(), TestCaseError> {
    let lanes = std::iter::once(c.style.iter().map(|s| (s.start, s.end)).collect::<Vec<_>>())
        .chain(
            c.parts
                .iter()
                .map(|(_, v)| v.iter().map(|s| (s.start, s.end)).collect()),
        )
        .chain(std::iter::once(
            c.text.iter().map(|t| (t.start, t.end)).collect(),
        ));
    for lane in lanes {
        for w in lane.windows(2) {
            prop_assert!(w[0].1 <= w[1].0, "compiled intervals overlap: {:?}", w);
        }
        for &(s, e) in &lane {
            prop_assert!(s < e && e <= c.frames);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn random_edits_keep_invariants_and_undo_exactly(
        frames in 16u32..240,
        demo in any::<bool>(),
        ops in prop::collection::vec(op(), 1..40),
    ) {
        let start = base(frames, demo);
        let mut ed = Editor::new(start.clone());
        ed.set_history_limit(10_000);
        let mut prev = start.compile();
        for op in &ops {
            run(&mut ed, op)?;
            // Compile is deterministic and well formed.
            let c = ed.timeline().compile();
            prop_assert_eq!(&c, &ed.timeline().clone().compile());
            check_compiled(&c)?;
            // changed_range is sound (nothing outside differs) and tight (its ends differ).
            let n = prev.frames.max(c.frames);
            match changed_range(&prev, &c) {
                None => for f in 0..n {
                    prop_assert_eq!(conditions(&prev, f), conditions(&c, f));
                },
                Some(r) => {
                    prop_assert!(r.start < r.end && r.end <= n as usize);
                    for f in (0..r.start).chain(r.end..n as usize) {
                        prop_assert_eq!(conditions(&prev, f as u32), conditions(&c, f as u32));
                    }
                    prop_assert_ne!(conditions(&prev, r.start as u32), conditions(&c, r.start as u32));
                    prop_assert_ne!(conditions(&prev, r.end as u32 - 1), conditions(&c, r.end as u32 - 1));
                }
            }
            prev = c;
        }
        // Go to the newest state, undo everything, redo everything.
        while ed.redo() {}
        let top = ed.timeline().clone();
        while ed.undo() {}
        prop_assert_eq!(ed.timeline(), &start);
        prop_assert!(!ed.is_dirty());
        while ed.redo() {}
        prop_assert_eq!(ed.timeline(), &top);
    }

    #[test]
    fn without_undo_redo_gives_the_end_state(
        frames in 16u32..240,
        ops in prop::collection::vec(op(), 1..30),
    ) {
        let ops: Vec<Op> = ops.into_iter().filter(|o| !matches!(o, Op::Undo | Op::Redo)).collect();
        let start = base(frames, true);
        let mut ed = Editor::new(start.clone());
        ed.set_history_limit(10_000);
        for op in &ops {
            run(&mut ed, op)?;
        }
        let end = ed.timeline().clone();
        while ed.undo() {}
        prop_assert_eq!(ed.timeline(), &start);
        while ed.redo() {}
        prop_assert_eq!(ed.timeline(), &end);
    }

    #[test]
    fn save_load_round_trips(
        frames in 16u32..240,
        demo in any::<bool>(),
        ops in prop::collection::vec(op(), 0..30),
    ) {
        let mut ed = Editor::new(base(frames, demo));
        for op in &ops {
            run(&mut ed, op)?;
        }
        let t = ed.timeline();
        let path = project_dir().join("project.json");
        let json = project::to_json(t, &path);
        let back = project::from_json(&json, &path).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&back, t);
        prop_assert_eq!(back.clip_ids(), t.clip_ids());
        prop_assert_eq!(back.compile(), t.compile());
        // References stay relative in the file and in the document.
        for lane in t.lanes() {
            if let Some(track) = back.style_lane(lane) {
                for c in &track.clips {
                    prop_assert!(c.reference.is_relative(), "{:?}", c.reference);
                }
            }
        }
        // The contract-only view (no extensions) still loads: strip ids and optional fields.
        let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
        let obj = v.as_object_mut().unwrap();
        for k in ["fps", "loop", "extra_text_tracks", "lanes", "next_id"] {
            obj.remove(k);
        }
        let stripped = project::from_json(&v.to_string(), Path::new("/x/p.json"));
        prop_assert!(stripped.is_ok(), "{:?}", stripped.err().map(|e| e.to_string()));
    }
}
