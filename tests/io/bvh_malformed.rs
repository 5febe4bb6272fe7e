//! Every file in tests/fixtures/malformed is one broken BVH: reading it must give an error that names
//! the file, the line where there is one, and the problem — never a panic, never a huge allocation.

use flexmogen::io::{bvh, IoError};
use std::collections::BTreeSet;
use std::path::Path;

/// (file, line in the message, what the message must say).
const CASES: &[(&str, Option<usize>, &str)] = &[
    ("brace_on_name_line.bvh", Some(6), "holds a brace"),
    (
        "channels_count_huge.bvh",
        Some(9),
        "CHANNELS says 4000000000 channels but lists 3",
    ),
    (
        "channels_count_mismatch.bvh",
        Some(9),
        "CHANNELS says 4 channels but lists 3",
    ),
    (
        "channels_count_missing.bvh",
        Some(9),
        "CHANNELS has no count",
    ),
    (
        "channels_in_end_site.bvh",
        Some(13),
        "unexpected 'CHANNELS' in the End Site of joint Spine",
    ),
    (
        "deep_nesting.bvh",
        Some(1027),
        "nested deeper than 256 levels",
    ),
    (
        "duplicate_channel.bvh",
        Some(9),
        "channel Zrotation is listed twice",
    ),
    (
        "duplicate_joint_name.bvh",
        Some(6),
        "'Hips' is used twice (first at line 2)",
    ),
    ("empty.bvh", None, "empty file"),
    (
        "end_site_without_offset.bvh",
        Some(12),
        "End Site of joint Spine has no OFFSET",
    ),
    ("end_without_site.bvh", Some(10), "expected 'End Site'"),
    ("extra_close_brace.bvh", Some(16), "unmatched '}'"),
    (
        "frame_time_not_a_number.bvh",
        Some(18),
        "frame time 'fast' is not a number",
    ),
    (
        "frames_claim_2g.bvh",
        Some(17),
        "claims 2000000000 frames but only 2 frame lines follow",
    ),
    (
        "frames_claim_too_few.bvh",
        Some(20),
        "more frame lines than the 1 that 'Frames:' (line 17) claims",
    ),
    (
        "frames_claim_too_many.bvh",
        Some(17),
        "claims 5 frames but only 2 frame lines follow",
    ),
    (
        "frames_negative.bvh",
        Some(17),
        "frame count '-2' is not a whole number",
    ),
    (
        "frames_not_a_number.bvh",
        Some(17),
        "frame count 'many' is not a whole number",
    ),
    ("frames_overflow.bvh", Some(17), "is not a whole number"),
    ("hierarchy_inside_joint.bvh", Some(9), "a second HIERARCHY"),
    (
        "huge_frame_time.bvh",
        Some(18),
        "frame time 100000 s is above the 1 s maximum",
    ),
    (
        "inf_value.bvh",
        Some(19),
        "motion value 6 ('inf') is not a finite number",
    ),
    (
        "joint_inside_end_site.bvh",
        Some(13),
        "unexpected 'JOINT' in the End Site of joint Spine",
    ),
    (
        "joint_without_offset.bvh",
        Some(6),
        "joint Spine has no OFFSET",
    ),
    (
        "missing_close_brace.bvh",
        Some(15),
        "joint Hips (line 2) is missing its '}'",
    ),
    (
        "missing_frame_time.bvh",
        Some(18),
        "expected 'Frame Time: <seconds>'",
    ),
    (
        "missing_frames_line.bvh",
        Some(17),
        "expected 'Frames: <count>'",
    ),
    (
        "missing_open_brace.bvh",
        Some(7),
        "expected '{' to open joint Spine (line 6)",
    ),
    (
        "motion_only.bvh",
        Some(1),
        "expected HIERARCHY at the start",
    ),
    (
        "msvc_nan_value.bvh",
        Some(20),
        "motion value 4 ('-1.#IND') is not a number",
    ),
    (
        "nan_frame_time.bvh",
        Some(18),
        "is not a positive number of seconds",
    ),
    (
        "nan_value.bvh",
        Some(20),
        "motion value 4 ('NaN') is not a finite number",
    ),
    (
        "negative_frame_time.bvh",
        Some(18),
        "frame time -0.0333333 is not a positive number",
    ),
    ("no_channels_at_all.bvh", Some(16), "no channels to animate"),
    (
        "no_hierarchy.bvh",
        Some(1),
        "expected HIERARCHY at the start of the file, found 'ROOT Hips'",
    ),
    ("no_motion_section.bvh", Some(16), "no MOTION section"),
    (
        "non_ascii_in_motion.bvh",
        Some(20),
        "non-ASCII character in the motion data",
    ),
    (
        "non_number_value.bvh",
        Some(20),
        "motion value 4 ('abc') is not a number",
    ),
    ("non_utf8.bvh", Some(2), "not UTF-8"),
    (
        "offset_missing_value.bvh",
        Some(8),
        "OFFSET needs 3 numbers, found 2",
    ),
    (
        "offset_nan.bvh",
        Some(8),
        "OFFSET value 'nan' is not a finite number",
    ),
    (
        "offset_not_a_number.bvh",
        Some(8),
        "OFFSET value 'ten' is not a number",
    ),
    (
        "overflow_value.bvh",
        Some(20),
        "motion value 7 ('1e39') is not a finite number",
    ),
    (
        "root_inside_joint.bvh",
        Some(10),
        "a second ROOT inside joint Spine",
    ),
    (
        "root_name_only_colon.bvh",
        Some(2),
        "ROOT name ':' is not a usable name",
    ),
    (
        "second_channels_line.bvh",
        Some(10),
        "a second CHANNELS in joint Spine",
    ),
    (
        "second_offset.bvh",
        Some(9),
        "a second OFFSET in joint Spine",
    ),
    ("stray_open_brace.bvh", Some(6), "unexpected '{'"),
    (
        "text_instead_of_motion.bvh",
        Some(16),
        "expected MOTION after the hierarchy, found 'ANIMATION'",
    ),
    (
        "tiny_frame_time.bvh",
        Some(18),
        "below the 0.00001 s minimum",
    ),
    (
        "too_few_values.bvh",
        Some(20),
        "frame line has 8 values but the hierarchy has 9 channels",
    ),
    ("too_many_joints.bvh", Some(4098), "more than 1024 joints"),
    (
        "too_many_values.bvh",
        Some(20),
        "frame line has 10 values but the hierarchy has 9 channels",
    ),
    (
        "truncated_after_frames.bvh",
        Some(18),
        "file ends before the 'Frame Time:' line",
    ),
    (
        "truncated_mid_hierarchy.bvh",
        Some(9),
        "file ends inside the hierarchy: joint Spine (line 6) is not closed",
    ),
    (
        "truncated_mid_motion.bvh",
        Some(20),
        "frame line has 4 values but the hierarchy has 9 channels",
    ),
    (
        "two_end_sites.bvh",
        Some(14),
        "a second End Site in joint Spine",
    ),
    ("two_hierarchies.bvh", Some(2), "a second HIERARCHY section"),
    (
        "two_position_channels.bvh",
        Some(5),
        "joint Hips has 2 position channels",
    ),
    (
        "two_roots.bvh",
        Some(16),
        "a second ROOT: only one skeleton per file is supported",
    ),
    (
        "two_rotation_channels.bvh",
        Some(9),
        "joint Spine has 2 rotation channels",
    ),
    (
        "unknown_channel.bvh",
        Some(9),
        "unknown channel 'Wrotation'",
    ),
    (
        "unknown_keyword.bvh",
        Some(6),
        "unexpected 'SCALE' in joint Hips",
    ),
    ("unnamed_joint.bvh", Some(6), "JOINT has no name"),
    ("unnamed_root.bvh", Some(2), "ROOT has no name"),
    ("whitespace_only.bvh", None, "empty file"),
    (
        "zero_frame_time.bvh",
        Some(18),
        "frame time 0 is not a positive number",
    ),
    ("zero_frames.bvh", Some(17), "the clip has no frames"),
    // Found by `scripts/fuzz.sh retarget`: a 30-digit value before a bad one; the long value made
    // bvh_anim's float parser overflow (a panic with overflow checks) before it reached the bad one.
    (
        "long_mantissa_then_not_a_number.bvh",
        Some(37),
        "motion value 4 ('abc') is not a number",
    ),
    // Also found by fuzzing: long tokens that are not numbers, whose digit prefix overflowed it too.
    (
        "long_value_not_a_number.bvh",
        Some(36),
        "motion value 4 ('0.00000000000000000000A000000') is not a number",
    ),
    (
        "long_value_with_nul_bytes.bvh",
        Some(36),
        "motion value 4 (",
    ),
    // Fuzzing again: a long OFFSET value, respelled shorter, then a bad motion value whose error
    // was located with the offsets of the text before respelling (a slice past its end).
    (
        "long_offset_then_infinite_value.bvh",
        Some(21),
        "motion value 7 ('1e39') is not a finite number",
    ),
    (
        "long_offset_then_nan_value.bvh",
        Some(20),
        "motion value 4 ('NaN') is not a finite number",
    ),
    // Finite but beyond any capture: refused, not converted and written back.
    (
        "offset_huge.bvh",
        Some(8),
        "OFFSET value '1e15' is larger than the 1e8 limit",
    ),
    (
        "value_huge.bvh",
        Some(20),
        "motion value 4 ('1e30') is larger than the 1e8 limit",
    ),
];

fn dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/malformed")
}

#[test]
fn table_covers_the_folder() {
    let on_disk: BTreeSet<String> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let listed: BTreeSet<String> = CASES.iter().map(|c| c.0.to_string()).collect();
    assert_eq!(
        on_disk, listed,
        "every malformed file needs a row in CASES and vice versa"
    );
}

#[test]
fn every_malformed_file_is_a_typed_error() {
    let mut failures = Vec::new();
    for &(name, line, reason) in CASES {
        let path = dir().join(name);
        let err = match bvh::read_file(&path) {
            Ok(_) => {
                failures.push(format!("{name}: read without error"));
                continue;
            }
            Err(e) => e,
        };
        let msg = err.to_string();
        let want_prefix = match line {
            Some(l) => format!("{name}:{l}: "),
            None => format!("{name}: "),
        };
        if !msg.contains(&want_prefix) || !msg.contains(reason) {
            failures.push(format!(
                "{name}: got {msg:?}, want {want_prefix:?} and {reason:?}"
            ));
        }
        if !matches!(err, IoError::Parse { .. } | IoError::Invalid { .. }) {
            failures.push(format!("{name}: wrong kind {err:?}"));
        }
        assert_eq!(err.line(), line, "{name}");
        // The in-memory entry point says the same.
        let bytes = std::fs::read(&path).unwrap();
        let again = bvh::parse(&path, &bytes).unwrap_err().to_string();
        assert_eq!(again, msg);
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let path = dir().join("does_not_exist.bvh");
    let err = bvh::read_file(&path).unwrap_err();
    assert!(matches!(err, IoError::Io { .. }));
    assert!(err.to_string().contains("does_not_exist.bvh"));
}

/// A device with no size and no end is refused on its first bytes, not read for gigabytes.
#[cfg(unix)]
#[test]
fn endless_device_is_refused_at_once() {
    let path = Path::new("/dev/full");
    if !path.exists() {
        return;
    }
    let t = std::time::Instant::now();
    for err in [
        bvh::read_file(path).unwrap_err(),
        bvh::read_file_window(path, 4.0).unwrap_err(),
    ] {
        let msg = err.to_string();
        assert!(msg.starts_with("/dev/full:1: not a BVH file"), "{msg}");
    }
    assert!(t.elapsed().as_secs_f32() < 1.0, "{:?}", t.elapsed());
}
