//! Valid spellings of the same BVH must read to the same world positions: line endings, whitespace,
//! blank lines, a byte-order mark, number formats, 3- vs 6-channel joints, other rotation orders, leaves
//! without End Site, names with colons.

use flexmogen::io::bvh::{self, BvhClip, JointChannels};
use flexmogen::motion::EulerOrder;
use std::path::Path;

fn fixture(rel: &str) -> BvhClip {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel);
    let mut clip = bvh::read_file(&p).unwrap();
    clip.motion = clip.motion.slice(0, 4);
    clip
}

/// The canonical texts: a CMU clip (root 6 channels ZYX, others 3) and a Bandai clip (6 channels on
/// every joint, ZXY), four frames each, as our writer spells them.
fn canonical() -> Vec<(BvhClip, String)> {
    ["cmu/131_01.bvh", "bandai/dataset-2_run_active_001.bvh"]
        .into_iter()
        .map(|rel| {
            let c = fixture(rel);
            let text = bvh::to_string(&c.motion, &c.channels);
            (bvh::parse(Path::new(rel), text.as_bytes()).unwrap(), text)
        })
        .collect()
}

fn read(name: &str, text: impl AsRef<[u8]>) -> BvhClip {
    bvh::parse(Path::new(name), text.as_ref()).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Same joints (by index) in the same world places at every frame.
fn assert_same_world(name: &str, a: &BvhClip, b: &BvhClip, tol: f32) {
    assert_eq!(a.motion.num_joints(), b.motion.num_joints(), "{name}");
    assert_eq!(a.motion.num_frames(), b.motion.num_frames(), "{name}");
    assert!((a.motion.fps - b.motion.fps).abs() < 1e-3, "{name}");
    let (pa, pb) = (a.motion.world_positions(), b.motion.world_positions());
    let worst = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| x.distance(*y))
        .fold(0f32, f32::max);
    assert!(worst < tol, "{name}: world positions differ by {worst} cm");
}

/// Text after `MOTION`'s frame-time line, split into its frame lines.
fn split_motion(text: &str) -> (&str, Vec<&str>) {
    let at = text.find("Frame Time:").unwrap();
    let eol = at + text[at..].find('\n').unwrap() + 1;
    (&text[..eol], text[eol..].lines().collect())
}

#[test]
fn whitespace_and_line_ending_variants() {
    for (base, text) in canonical() {
        let variants: Vec<(&str, String)> = vec![
            ("crlf", text.replace('\n', "\r\n")),
            ("lone_cr", text.replace('\n', "\r")),
            ("spaces", text.replace('\t', "    ")),
            (
                "ragged_whitespace",
                text.lines()
                    .map(|l| format!("  \t{}  \t", l.replace(' ', " \t  ")))
                    .collect::<Vec<_>>()
                    .join("\n"),
            ),
            (
                "blank_lines",
                text.lines()
                    .map(|l| format!("\n{l}\n \t"))
                    .collect::<Vec<_>>()
                    .join("\n"),
            ),
            ("bom", format!("\u{feff}{text}")),
            ("no_final_newline", text.trim_end().to_string()),
            (
                "frames_without_space",
                text.replacen("Frames: ", "Frames:", 1).replacen(
                    "Frame Time: ",
                    "Frame Time:\t",
                    1,
                ),
            ),
        ];
        for (name, v) in variants {
            assert_same_world(name, &base, &read(name, v), 1e-6);
        }
    }
}

#[test]
fn number_format_variants() {
    for (base, text) in canonical() {
        let (head, frames) = split_motion(&text);
        let reformat = |f: &dyn Fn(f32) -> String| {
            let mut s = head.to_string();
            for line in &frames {
                let vals: Vec<String> = line
                    .split_whitespace()
                    .map(|t| f(t.parse().unwrap()))
                    .collect();
                s += &vals.join(" ");
                s += "\n";
            }
            s
        };
        let sci = reformat(&|v| format!("{v:e}"));
        assert_same_world("scientific", &base, &read("scientific", sci), 1e-6);
        let short = reformat(&|v| format!("{v}"));
        assert_same_world("shortest", &base, &read("shortest", short), 1e-6);
        let plus = reformat(&|v| {
            if v >= 0.0 {
                format!("+{v:.6}")
            } else {
                format!("{v:.6}")
            }
        });
        assert_same_world("plus_sign", &base, &read("plus_sign", plus), 1e-6);
        // Fixed point with 40 decimals: bvh_anim's float parser overflowed on such mantissas (found
        // by fuzzing), so they reach it respelled.
        let long = reformat(&|v| format!("{v:.40}"));
        assert_same_world("forty_decimals", &base, &read("forty_decimals", long), 1e-6);
        // The header's numbers too: every OFFSET value and the frame time.
        let header: String = head
            .lines()
            .map(|l| {
                let t = l.trim_start();
                let indent = &l[..l.len() - t.len()];
                let (key, nums) = if let Some(r) = t.strip_prefix("OFFSET") {
                    ("OFFSET", r)
                } else if let Some(r) = t.strip_prefix("Frame Time:") {
                    ("Frame Time:", r)
                } else {
                    return format!("{l}\n");
                };
                let nums: Vec<String> = nums
                    .split_whitespace()
                    .map(|v| format!("{:.40}", v.parse::<f32>().unwrap()))
                    .collect();
                format!("{indent}{key} {}\n", nums.join(" "))
            })
            .collect();
        let text = header + &frames.join("\n") + "\n";
        assert_same_world("long_header", &base, &read("long_header", text), 1e-4);
    }
}

#[test]
fn layout_variants_give_the_same_pose() {
    for (base, _) in canonical() {
        let m = &base.motion;
        let n = m.num_joints();
        let moves_off_rest = |j: usize| {
            let rest = m.skeleton.joints[j].offset;
            (0..m.num_frames()).any(|f| m.translations(f)[j].distance(rest) > 1e-4)
        };
        let layouts: Vec<(&str, Vec<JointChannels>)> = vec![
            (
                "all_six_channels",
                (0..n)
                    .map(|j| JointChannels {
                        has_position: true,
                        order: base.channels[j].order,
                    })
                    .collect(),
            ),
            (
                // Position channels only where they move the joint off its rest offset (Bandai's
                // Hips carries the root motion under a static joint_Root).
                "three_channels",
                (0..n)
                    .map(|j| JointChannels {
                        has_position: j == 0 || moves_off_rest(j),
                        order: base.channels[j].order,
                    })
                    .collect(),
            ),
            (
                "xyz_order",
                (0..n)
                    .map(|j| JointChannels {
                        has_position: base.channels[j].has_position,
                        order: EulerOrder::XYZ,
                    })
                    .collect(),
            ),
            (
                "mixed_orders",
                (0..n)
                    .map(|j| JointChannels {
                        has_position: j % 3 == 0 || moves_off_rest(j),
                        order: EulerOrder::ALL[j % 6],
                    })
                    .collect(),
            ),
        ];
        for (name, layout) in layouts {
            let text = bvh::to_string(m, &layout);
            let back = read(name, &text);
            assert_same_world(name, &base, &back, 1e-3);
            for (j, (got, want)) in back.channels.iter().zip(&layout).enumerate() {
                assert_eq!(got.order, want.order, "{name}");
                assert_eq!(got.has_position, want.has_position || j == 0, "{name}");
            }
        }
    }
}

#[test]
fn leaves_without_end_site_and_names_with_colons() {
    for (base, text) in canonical() {
        // Drop every End Site block (4 lines each).
        let mut out = Vec::new();
        let mut lines = text.lines();
        while let Some(l) = lines.next() {
            if l.trim() == "End Site" {
                for _ in 0..3 {
                    lines.next();
                }
            } else {
                out.push(l);
            }
        }
        let no_sites = read("no_end_sites", out.join("\n"));
        assert_same_world("no_end_sites", &base, &no_sites, 1e-6);
        assert!(no_sites
            .motion
            .skeleton
            .joints
            .iter()
            .all(|j| j.end_site.is_none()));

        let colons = text
            .replace("ROOT ", "ROOT mixamorig:")
            .replace("JOINT ", "JOINT mixamorig:");
        let c = read("colons", colons);
        assert_same_world("colons", &base, &c, 1e-6);
        assert!(c
            .motion
            .skeleton
            .names()
            .all(|n| n.starts_with("mixamorig:")));
    }
}

#[test]
fn names_that_become_one_once_written_stay_apart() {
    // Found by fuzzing: a name with a space is written with `_`, and then equals another joint's.
    let text = "HIERARCHY\nROOT R\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
                JOINT T J21\n{\nOFFSET 0 1 0\n}\nJOINT T_J21\n{\nOFFSET 0 2 0\n}\n\
                JOINT T_J21_2\n{\nOFFSET 0 3 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.0333333\n0 0 0\n";
    let a = read("alike.bvh", text);
    assert_eq!(a.motion.num_joints(), 4);
    let written = bvh::to_string(&a.motion, &a.channels);
    let b = read("again.bvh", &written);
    let names: Vec<&str> = b.motion.skeleton.names().collect();
    // The names that need no respelling keep theirs; the respelled one takes the first free suffix.
    assert_eq!(names, ["R", "T_J21_3", "T_J21", "T_J21_2"], "{written}");
    assert_same_world("again", &a, &b, 1e-6);
}

#[test]
fn hand_written_small_files() {
    // One joint with an End Site: bvh_anim alone would take the End Site offset for the root's.
    let single = "HIERARCHY\nROOT Hips\n{\n  OFFSET 1 2 3\n  CHANNELS 3 Yrotation Xrotation Zrotation\n  \
                  End Site\n  {\n    OFFSET 0 10 0\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.04\n0 0 0\n90 0 0\n";
    let c = read("single", single);
    assert_eq!(c.motion.num_joints(), 1);
    assert_eq!(c.motion.fps, 25.0);
    assert_eq!(
        c.motion.skeleton.joints[0].offset.to_array(),
        [1.0, 2.0, 3.0]
    );
    assert_eq!(c.motion.world_positions()[1].to_array(), [1.0, 2.0, 3.0]);
    assert_eq!(c.channels[0].order, EulerOrder::YXZ);

    // The last leaf has no End Site (bvh_anim alone drops such a joint), position channels in any
    // axis order, a non-root joint with position channels, a joint with no CHANNELS line.
    let odd = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 6 Zposition Xposition Yposition Xrotation Yrotation Zrotation\n\
               JOINT B\n{\nOFFSET 0 5 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
               JOINT C\n{\nOFFSET 0 5 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.0083333\n\
               3 1 2 0 0 90 0 7 0 0 0 0\n";
    let c = read("odd", odd);
    let names: Vec<&str> = c.motion.skeleton.names().collect();
    assert_eq!(names, ["A", "B", "C"]);
    assert_eq!(c.motion.fps, 120.0);
    let w = c.motion.world_positions();
    // Root at (1,2,3) (Z came first); B sits 7 up in A's frame, rotated 90° about Z: (-7,0,0).
    assert!((w[0] - glam::Vec3::new(1.0, 2.0, 3.0)).length() < 1e-5);
    assert!(
        (w[1] - glam::Vec3::new(-6.0, 2.0, 3.0)).length() < 1e-5,
        "{:?}",
        w[1]
    );
    assert!(
        (w[2] - glam::Vec3::new(-11.0, 2.0, 3.0)).length() < 1e-5,
        "{:?}",
        w[2]
    );
    assert!(!c.channels[2].has_position);
}

#[test]
fn unicode_whitespace_in_the_hierarchy_is_an_error_not_a_guess() {
    let (_, text) = &canonical()[0];
    for (from, to) in [
        ("ROOT ", "\u{a0}ROOT "),
        ("MOTION", "MOTION\u{2003}"),
        ("Frame Time:", "Frame\u{a0}Time:"),
    ] {
        let bad = text.replacen(from, to, 1);
        let e = bvh::parse(Path::new("nbsp.bvh"), bad.as_bytes()).unwrap_err();
        assert!(e.to_string().starts_with("nbsp.bvh:"), "{e}");
    }
}
