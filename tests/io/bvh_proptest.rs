//! Property tests of the BVH reader and writer: (a) mangled text never panics, it reads or it is an
//! error; (b) random skeletons and motions survive to_string → parse.

use flexmogen::io::bvh::{self, JointChannels};
use flexmogen::motion::{EulerOrder, Joint, Motion, Skeleton};
use glam::Vec3;
use proptest::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// A real file cut down to its hierarchy and five frames, in its own spelling (tabs, trailing
/// spaces), so that mutations hit every part of the format.
fn base_text() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/bandai/dataset-2_run_active_001.bvh");
        let full = std::fs::read_to_string(p).unwrap();
        let mut out = String::new();
        let mut frames_left = None;
        for line in full.lines() {
            if line.starts_with("Frames:") {
                out += "Frames: 5\n";
                continue;
            }
            if let Some(n) = frames_left.as_mut() {
                if *n == 0 {
                    break;
                }
                *n -= 1;
            }
            if line.starts_with("Frame Time:") {
                frames_left = Some(5);
            }
            out += line;
            out += "\n";
        }
        assert!(bvh::parse(Path::new("base"), out.as_bytes()).is_ok());
        out
    })
}

/// Bits of BVH that, dropped in anywhere, make for interesting breakage.
const SNIPPETS: &[&str] = &[
    "{",
    "}",
    "\n",
    "\r",
    "\r\n",
    " ",
    "\t",
    ":",
    "ROOT",
    "ROOT X",
    "JOINT",
    "JOINT Y",
    "End Site",
    "End",
    "HIERARCHY",
    "MOTION",
    "OFFSET",
    "OFFSET 1 2",
    "CHANNELS",
    "CHANNELS 9999999999",
    "CHANNELS 3 Xrotation",
    "Xposition",
    "Frames: 2000000000",
    "Frames:",
    "Frame Time: -1",
    "Frame Time: 0",
    "nan",
    "inf",
    "-1.#IND",
    "1e40",
    "\u{feff}",
    "\u{a0}",
    "é",
    "\0",
    "-",
    ".",
];

#[derive(Clone, Debug)]
enum Edit {
    SetByte(usize, u8),
    InsertByte(usize, u8),
    Delete(usize, usize),
    Truncate(usize),
    Snippet(usize, usize),
    DuplicateLine(usize),
    DeleteLine(usize),
    /// Harmless edits, so that some mangled files still read: another digit, more whitespace.
    Digit(usize, u8),
    Space(usize, bool),
}

fn edit() -> impl Strategy<Value = Edit> {
    let pos = any::<usize>();
    prop_oneof![
        1 => (pos, any::<u8>()).prop_map(|(p, b)| Edit::SetByte(p, b)),
        1 => (pos, any::<u8>()).prop_map(|(p, b)| Edit::InsertByte(p, b)),
        1 => (pos, 1usize..64).prop_map(|(p, n)| Edit::Delete(p, n)),
        1 => pos.prop_map(Edit::Truncate),
        1 => (pos, 0..SNIPPETS.len()).prop_map(|(p, s)| Edit::Snippet(p, s)),
        1 => pos.prop_map(Edit::DuplicateLine),
        1 => pos.prop_map(Edit::DeleteLine),
        4 => (pos, 0u8..10).prop_map(|(p, d)| Edit::Digit(p, d)),
        2 => (pos, any::<bool>()).prop_map(|(p, t)| Edit::Space(p, t)),
    ]
}

fn apply(bytes: &mut Vec<u8>, e: &Edit) {
    let len = bytes.len().max(1);
    let line_span = |bytes: &[u8], p: usize| {
        let p = p % bytes.len().max(1);
        let start = bytes[..p]
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |i| i + 1);
        let end = bytes[p..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |i| p + i + 1);
        (start, end)
    };
    match *e {
        Edit::SetByte(p, b) if !bytes.is_empty() => bytes[p % len] = b,
        Edit::InsertByte(p, b) => bytes.insert(p % (bytes.len() + 1), b),
        Edit::Delete(p, n) if !bytes.is_empty() => {
            let s = p % len;
            let e = (s + n).min(bytes.len());
            bytes.drain(s..e);
        }
        Edit::Truncate(p) => bytes.truncate(p % (bytes.len() + 1)),
        Edit::Snippet(p, s) => {
            let at = p % (bytes.len() + 1);
            let snip = SNIPPETS[s].as_bytes();
            bytes.splice(at..at, snip.iter().copied());
        }
        Edit::DuplicateLine(p) if !bytes.is_empty() => {
            let (s, e) = line_span(bytes, p);
            let line: Vec<u8> = bytes[s..e].to_vec();
            bytes.splice(e..e, line);
        }
        Edit::DeleteLine(p) if !bytes.is_empty() => {
            let (s, e) = line_span(bytes, p);
            bytes.drain(s..e);
        }
        Edit::Digit(p, d) if !bytes.is_empty() => {
            let from = p % len;
            if let Some(i) = bytes[from..].iter().position(u8::is_ascii_digit) {
                bytes[from + i] = b'0' + d;
            }
        }
        Edit::Space(p, tab) if !bytes.is_empty() => {
            let from = p % len;
            if let Some(i) = bytes[from..].iter().position(|&b| b == b' ' || b == b'\t') {
                bytes.insert(from + i, if tab { b'\t' } else { b' ' });
            }
        }
        _ => {}
    }
}

/// Cases per property: 5,000 in the suite; `PROPTEST_CASES=N` for a longer fuzzing run.
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5000)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn mangled_text_never_panics(edits in prop::collection::vec(edit(), 1..6)) {
        let mut bytes = base_text().as_bytes().to_vec();
        for e in &edits {
            apply(&mut bytes, e);
        }
        match bvh::parse(Path::new("mangled.bvh"), &bytes) {
            Ok(clip) => {
                let m = &clip.motion;
                prop_assert!(m.num_frames() > 0 && m.num_joints() > 0);
                prop_assert!(m.rotations.iter().all(|q| q.is_finite()));
                prop_assert!(m.translations.iter().all(|t| t.is_finite()));
                prop_assert_eq!(clip.channels.len(), m.num_joints());
                // Whatever reads must write back to text that reads again.
                let text = bvh::to_string(m, &clip.channels);
                let again = bvh::parse(Path::new("again.bvh"), text.as_bytes());
                prop_assert!(again.is_ok(), "{:?}", again.err());
                // And onto the model skeleton: retargeted, or an error naming the file.
                if let Err(e) = flexmogen::io::retarget::retarget(Path::new("mangled.bvh"), m) {
                    prop_assert!(e.to_string().starts_with("mangled.bvh"), "{}", e);
                }
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("mangled.bvh"), "{}", msg);
                // The catch_unwind fallback must never be what answers.
                prop_assert!(!msg.contains("gave up"), "bvh_anim panicked: {}", msg);
            }
        }
    }
}

/// A random clip: a tree of 1..30 joints whose parents come before them (in random, not depth-first,
/// order), random rotation orders and position channels, random angles and root motion.
fn clip() -> impl Strategy<Value = (Motion, Vec<JointChannels>)> {
    (1usize..30, 1usize..5).prop_flat_map(|(n, frames)| {
        let parents = (1..n).map(|j| 0..j).collect::<Vec<_>>();
        let joint = (
            prop::array::uniform3(-20f32..20.0),
            prop::option::of(prop::array::uniform3(-10f32..10.0)),
            0..6usize,
            any::<bool>(),
        );
        let angles = prop::collection::vec(prop::array::uniform3(-180f32..180.0), n * frames);
        let moves = prop::collection::vec(prop::array::uniform3(-200f32..200.0), n * frames);
        let fps = prop::sample::select(vec![24.0f32, 25.0, 29.97, 30.0, 60.0, 120.0]);
        (
            parents,
            prop::collection::vec(joint, n),
            angles,
            moves,
            fps,
            Just(frames),
        )
            .prop_map(|(parents, joints, angles, moves, fps, frames)| {
                let n = joints.len();
                let skeleton = Skeleton {
                    joints: joints
                        .iter()
                        .enumerate()
                        .map(|(j, (off, site, _, _))| Joint {
                            name: format!("j{j}:part"),
                            parent: if j == 0 { None } else { Some(parents[j - 1]) },
                            offset: Vec3::from_array(*off),
                            end_site: site.map(Vec3::from_array),
                        })
                        .collect(),
                };
                let layout: Vec<JointChannels> = joints
                    .iter()
                    .enumerate()
                    .map(|(j, (_, _, o, pos))| JointChannels {
                        has_position: j == 0 || *pos,
                        order: EulerOrder::ALL[*o],
                    })
                    .collect();
                let mut m = Motion::rest(skeleton, fps, frames);
                for f in 0..frames {
                    for (j, l) in layout.iter().enumerate() {
                        let k = f * n + j;
                        m.rotations[k] = l.order.to_quat(angles[k]);
                        if l.has_position {
                            m.translations[k] = Vec3::from_array(moves[k]);
                        }
                    }
                }
                (m, layout)
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn random_clips_round_trip((motion, layout) in clip()) {
        let text = bvh::to_string(&motion, &layout);
        let back = bvh::parse(Path::new("random.bvh"), text.as_bytes())
            .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        let b = &back.motion;
        prop_assert_eq!(b.num_frames(), motion.num_frames());
        prop_assert_eq!(b.num_joints(), motion.num_joints());
        prop_assert!((b.fps - motion.fps).abs() < 1e-4 * motion.fps);
        // The writer goes depth-first, so match joints by name.
        let n = motion.num_joints();
        let map: Vec<usize> = motion
            .skeleton
            .names()
            .map(|name| b.skeleton.index_of(name).unwrap())
            .collect();
        for (j, &k) in map.iter().enumerate() {
            let (ja, jb) = (&motion.skeleton.joints[j], &b.skeleton.joints[k]);
            prop_assert_eq!(ja.parent.map(|p| map[p]), jb.parent);
            prop_assert!((ja.offset - jb.offset).length() < 1e-5);
            prop_assert_eq!(back.channels[k].order, layout[j].order);
        }
        let (pa, pb) = (motion.world_positions(), b.world_positions());
        for f in 0..motion.num_frames() {
            for (j, &k) in map.iter().enumerate() {
                let d = pa[f * n + j].distance(pb[f * n + k]);
                prop_assert!(d < 1e-3, "frame {} joint {}: {} cm", f, j, d);
            }
        }
        // bvh_anim reads our text on its own as well.
        let raw = bvh_anim::from_str(&text);
        prop_assert!(raw.is_ok(), "{:?}", raw.err());
    }
}

/// A long capture read by its middle window equals the window cut from the whole file.
#[test]
fn a_long_file_is_read_by_its_middle_window() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/bandai/dataset-2_walk_elderly_002.bvh");
    let text = std::fs::read_to_string(&src).unwrap();
    let (head, frames) = text.split_at(text.find("Frame Time:").unwrap());
    let (ft_line, body) = frames.split_at(frames.find('\n').unwrap() + 1);
    let lines: Vec<&str> = body.lines().filter(|l| !l.trim().is_empty()).collect();
    // Six copies: about 83 s at 30 fps, longer than the 68 s window.
    let mut long: String = head
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("Frames:") {
                format!("Frames: {}\n", lines.len() * 6)
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    long.push_str(ft_line);
    for _ in 0..6 {
        for l in &lines {
            long.push_str(l);
            long.push('\n');
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("long.bvh");
    std::fs::write(&p, &long).unwrap();
    let whole = bvh::read_file(&p).unwrap().motion;
    let seconds = flexmogen::inference::worker::REFERENCE_WINDOW_SECONDS;
    let window = bvh::read_file_window(&p, seconds).unwrap().motion;
    let cut = flexmogen::inference::worker::reference_window(&whole);
    assert!(window.num_frames() < whole.num_frames());
    assert_eq!(window.num_frames(), cut.num_frames());
    assert_eq!(window.rotations, cut.rotations);
    assert_eq!(window.translations, cut.translations);
    // A short file is read whole.
    let short = bvh::read_file_window(&src, seconds).unwrap().motion;
    assert_eq!(short.num_frames(), lines.len());
}
