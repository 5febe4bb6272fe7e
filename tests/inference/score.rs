//! The Score compiler: token assignment, overlap, per-part fallback, strength, bad input, diff.

use flexmogen::inference::score::*;
use flexmogen::model::text::{TextEmbedding, TEXT_DIM};
use flexmogen::motion::rig::BodyPart;
use std::path::{Path, PathBuf};

use crate::common::{fake_embedding, FakeText};

fn code(v: f32) -> StyleCode {
    let mut c = [0.0; STYLE_DIM];
    for (i, x) in c.iter_mut().enumerate() {
        *x = v + i as f32 * 1e-3;
    }
    StyleCode(c)
}

fn text(start: i64, end: i64, prompt: &str) -> TextInterval {
    TextInterval {
        blend_in: 0,
        start,
        end,
        prompt: prompt.into(),
    }
}

fn style(start: i64, end: i64, code: StyleCode, strength: f32) -> StyleInterval {
    StyleInterval {
        blend_in: 0,
        start,
        end,
        code,
        strength,
    }
}

fn compile(input: &ScoreInput) -> Score {
    Score::compile(input, &mut FakeText::default()).unwrap()
}

fn prompt_at(score: &Score, k: usize) -> Option<TextEmbedding> {
    score.text_mask[k].then(|| score.text_at(k).try_into().unwrap())
}

#[test]
fn token_count_is_ceil_of_frames_over_4() {
    for frames in 1..=41 {
        let s = compile(&ScoreInput {
            frames,
            ..Default::default()
        });
        assert_eq!(s.tokens, frames.div_ceil(4), "frames {frames}");
        assert_eq!(s.text.len(), s.tokens * TEXT_DIM);
        assert_eq!(s.style.len(), s.tokens * STYLE_DIM);
        assert_eq!(s.style_mask.len(), s.tokens * NUM_STYLE_PARTS);
        assert!(s.text_mask.iter().all(|m| !m));
    }
    assert_eq!(tokens_for_frames(400), 100);
}

#[test]
fn text_in_force_per_token() {
    let input = ScoreInput {
        frames: 400,
        text: vec![text(0, 200, "walk"), text(200, 400, "wave")],
        ..Default::default()
    };
    let s = compile(&input);
    for k in 0..100 {
        let want = if k < 50 { "walk" } else { "wave" };
        assert_eq!(prompt_at(&s, k), Some(fake_embedding(want)), "token {k}");
    }

    // Boundary inside a token: token 1 covers frames 4..8 and samples frame 6.
    let s = compile(&ScoreInput {
        frames: 12,
        text: vec![text(0, 6, "a"), text(6, 12, "b"), text(100, 200, "off")],
        ..Default::default()
    });
    assert_eq!(prompt_at(&s, 0), Some(fake_embedding("a")));
    assert_eq!(prompt_at(&s, 1), Some(fake_embedding("b")));
    assert_eq!(prompt_at(&s, 2), Some(fake_embedding("b")));

    // A gap is masked and zero.
    let s = compile(&ScoreInput {
        frames: 40,
        text: vec![text(0, 8, "a"), text(24, 40, "b")],
        ..Default::default()
    });
    assert_eq!(
        s.text_mask,
        vec![true, true, false, false, false, false, true, true, true, true]
    );
    assert!(s.text_at(3).iter().all(|&v| v == 0.0));
}

#[test]
fn partial_last_token_reaches_interval_at_the_end() {
    // 10 frames: token 2 holds frames 8, 9 only and samples frame 9.
    let s = compile(&ScoreInput {
        frames: 10,
        text: vec![text(0, 8, "a"), text(8, 10, "b")],
        ..Default::default()
    });
    assert_eq!(s.tokens, 3);
    assert_eq!(prompt_at(&s, 2), Some(fake_embedding("b")));
}

#[test]
fn distinct_prompts_are_embedded_once_in_one_call() {
    let mut fake = FakeText::default();
    let input = ScoreInput {
        frames: 100,
        text: vec![
            text(0, 20, "walk"),
            text(20, 40, "run"),
            text(40, 60, "walk"),
            text(60, 64, "hidden"), // overwritten below, never in force
            text(56, 100, "run"),
        ],
        ..Default::default()
    };
    Score::compile(&input, &mut fake).unwrap();
    assert_eq!(
        fake.calls,
        vec![vec!["walk".to_string(), "run".to_string()]]
    );
}

#[test]
fn overlapping_intervals_later_wins() {
    let input = ScoreInput {
        frames: 100,
        text: vec![text(0, 100, "long"), text(40, 60, "short")],
        ..Default::default()
    };
    let s = compile(&input);
    for k in 0..25 {
        let want = if (10..15).contains(&k) {
            "short"
        } else {
            "long"
        };
        assert_eq!(prompt_at(&s, k), Some(fake_embedding(want)), "token {k}");
    }
    // Reversed list order: the long one, now later, covers everything.
    let mut rev = input.clone();
    rev.text.reverse();
    let s = compile(&rev);
    assert!((0..25).all(|k| prompt_at(&s, k) == Some(fake_embedding("long"))));

    // Same rule on a style track.
    let (a, b) = (code(1.0), code(2.0));
    let s = compile(&ScoreInput {
        frames: 40,
        style: vec![style(0, 40, a, 1.0), style(0, 20, b, 1.0)],
        ..Default::default()
    });
    assert_eq!(s.style_at(0), &b.0[..]);
    assert_eq!(s.style_at(9), &a.0[..]);
}

#[test]
fn style_slots_follow_lane_then_track_then_none() {
    let (w, l, r) = (code(1.0), code(2.0), code(3.0));
    let mut input = ScoreInput {
        frames: 400,
        style: vec![style(0, 200, w, 1.0)],
        ..Default::default()
    };
    input.parts[BodyPart::LeftArm] = vec![style(100, 300, l, 1.0)];
    input.parts[BodyPart::Root] = vec![style(0, 40, r, 1.0)];
    let s = compile(&input);
    for k in 0..100 {
        for part in StyleSlot::ALL {
            let got = &s.style_at(k)[slot_range(part)];
            let lane = match part {
                StyleSlot::LeftArm if (25..75).contains(&k) => Some(l),
                StyleSlot::Root if k < 10 => Some(r),
                _ => None,
            };
            let want = lane.or((k < 50).then_some(w));
            match want {
                Some(c) => {
                    assert!(s.has_part_style(k, part), "token {k} {part:?}");
                    assert_eq!(got, c.part(part), "token {k} {part:?}");
                }
                None => {
                    assert!(!s.has_part_style(k, part), "token {k} {part:?}");
                    assert!(got.iter().all(|&v| v == 0.0), "token {k} {part:?}");
                }
            }
        }
    }
    let any = s.style_token_mask();
    assert!(any[..75].iter().all(|&b| b) && any[75..].iter().all(|&b| !b));
}

#[test]
fn style_slots_are_the_networks_order() {
    let names: Vec<_> = StyleSlot::ALL.iter().map(|p| p.name()).collect();
    assert_eq!(
        names,
        [
            "left_leg",
            "right_leg",
            "spine",
            "left_arm",
            "right_arm",
            "root"
        ]
    );
    for (i, p) in StyleSlot::ALL.iter().enumerate() {
        assert_eq!(p.index(), i);
        assert_eq!(slot_range(*p), i * 64..(i + 1) * 64);
    }
    assert_eq!(NUM_STYLE_PARTS * PART_DIM, STYLE_DIM);
    use flexmogen::motion::rig::BodyPart;
    assert_eq!(lane_of(StyleSlot::LeftLeg), BodyPart::Legs);
    assert_eq!(lane_of(StyleSlot::RightLeg), BodyPart::Legs);
    assert_eq!(lane_of(StyleSlot::Root), BodyPart::Root);
    assert_eq!(lane_of(StyleSlot::Spine), BodyPart::Spine);
}

#[test]
fn legs_lane_fills_both_leg_slots_at_their_code_positions() {
    // A code whose slot i holds the value i: the Score must copy slot by slot, not reorder.
    let mut c = [0.0; STYLE_DIM];
    for (i, x) in c.iter_mut().enumerate() {
        *x = (i / PART_DIM) as f32 + 1.0;
    }
    let mut input = ScoreInput {
        frames: 16,
        ..Default::default()
    };
    input.parts[BodyPart::Legs] = vec![style(0, 16, StyleCode(c), 1.0)];
    let s = compile(&input);
    for k in 0..s.tokens {
        assert!(s.has_part_style(k, StyleSlot::LeftLeg));
        assert!(s.has_part_style(k, StyleSlot::RightLeg));
        assert!(!s.has_part_style(k, StyleSlot::Spine));
        assert!(s.style_at(k)[0..64].iter().all(|&v| v == 1.0));
        assert!(s.style_at(k)[64..128].iter().all(|&v| v == 2.0));
        assert!(s.style_at(k)[128..].iter().all(|&v| v == 0.0));
    }
}

#[test]
fn strength_zero_equals_no_style_and_scales_from_null() {
    let c = code(1.0);
    let base = ScoreInput {
        frames: 80,
        text: vec![text(0, 80, "walk")],
        ..Default::default()
    };
    let mut zero = base.clone();
    zero.style = vec![style(0, 80, c, 0.0)];
    assert_eq!(compile(&zero), compile(&base));

    let mut half = base.clone();
    half.style = vec![style(0, 80, c, 0.5)];
    let s = compile(&half);
    for (got, want) in s.style_at(3).iter().zip(&c.0) {
        assert!((got - 0.5 * want).abs() < 1e-6);
    }
    assert!(s.style_mask.iter().all(|&m| m));

    // Against a non-zero null: strength 0.5 lands half way between null and code.
    let null = code(-1.0);
    let s = Score::compile_with_null(&half, &mut FakeText::default(), &null).unwrap();
    for ((got, c), n) in s.style_at(0).iter().zip(&c.0).zip(&null.0) {
        assert!((got - (n + 0.5 * (c - n))).abs() < 1e-6);
    }

    // A strength-0 clip on a lane removes style from that part despite the whole-body track.
    let mut lane_off = base.clone();
    lane_off.style = vec![style(0, 80, c, 1.0)];
    lane_off.parts[BodyPart::Spine] = vec![style(0, 80, code(5.0), 0.0)];
    let s = compile(&lane_off);
    for k in 0..20 {
        for part in StyleSlot::ALL {
            assert_eq!(s.has_part_style(k, part), part != StyleSlot::Spine);
        }
    }
}

#[test]
fn bad_intervals_are_rejected_or_clamped() {
    let err = |input: ScoreInput| Score::compile(&input, &mut FakeText::default()).unwrap_err();

    assert!(matches!(err(ScoreInput::default()), ScoreError::NoFrames));
    let e = err(ScoreInput {
        frames: 40,
        text: vec![text(0, 10, "a"), text(20, 12, "b")],
        ..Default::default()
    });
    assert!(matches!(e, ScoreError::BadInterval { index: 1, .. }), "{e}");
    assert_eq!(
        e.to_string(),
        "text[1]: interval [20, 12) is empty or inverted"
    );
    let e = err(ScoreInput {
        frames: 40,
        text: vec![text(8, 8, "a")],
        ..Default::default()
    });
    assert!(matches!(e, ScoreError::BadInterval { .. }), "{e}");

    let mut lane = ScoreInput {
        frames: 40,
        ..Default::default()
    };
    lane.parts[BodyPart::LeftArm] = vec![style(0, 40, code(1.0), f32::NAN)];
    let e = err(lane.clone());
    assert!(
        e.to_string().starts_with("parts.left_arm[0]: strength"),
        "{e}"
    );
    lane.parts[BodyPart::LeftArm] = vec![style(0, 40, code(1.0), -1.0)];
    assert!(matches!(err(lane.clone()), ScoreError::BadStrength { .. }));
    let mut nan = code(1.0);
    nan.0[7] = f32::INFINITY;
    lane.parts[BodyPart::LeftArm] = vec![style(0, 40, nan, 1.0)];
    assert!(matches!(err(lane), ScoreError::BadCode { .. }));

    // Out of range: clamped to the sequence.
    let clamped = compile(&ScoreInput {
        frames: 10,
        text: vec![
            text(-50, 6, "a"),
            text(6, 1000, "b"),
            text(500, 600, "gone"),
        ],
        ..Default::default()
    });
    let plain = compile(&ScoreInput {
        frames: 10,
        text: vec![text(0, 6, "a"), text(6, 10, "b")],
        ..Default::default()
    });
    assert_eq!(clamped, plain);
}

#[test]
fn diff_finds_exactly_the_edited_range() {
    let w = code(1.0);
    let input = ScoreInput {
        frames: 400,
        text: vec![text(0, 200, "walk"), text(200, 400, "wave")],
        style: vec![style(0, 400, w, 1.0)],
        ..Default::default()
    };
    let a = compile(&input);
    assert_eq!(a.diff(&a.clone()), None);

    // New prompt over frames [100, 140): tokens 25..35.
    let mut edited = input.clone();
    edited.text.push(text(100, 140, "jump"));
    let b = compile(&edited);
    assert_eq!(a.diff(&b), Some(25..35));
    assert_eq!(b.diff(&a), Some(25..35));

    // A lane clip on one part over [300, 320): tokens 75..80.
    let mut lane = input.clone();
    lane.parts[BodyPart::RightArm] = vec![style(300, 320, code(2.0), 1.0)];
    assert_eq!(a.diff(&compile(&lane)), Some(75..80));

    // Strength change only.
    let mut weaker = input.clone();
    weaker.style = vec![style(0, 400, w, 1.0), style(40, 44, w, 0.5)];
    assert_eq!(a.diff(&compile(&weaker)), Some(10..11));

    // Longer sequence: the new tail differs.
    let mut longer = input.clone();
    longer.frames = 410;
    assert_eq!(a.diff(&compile(&longer)), Some(100..103));
}

#[test]
fn slice_takes_token_rows() {
    let mut input = ScoreInput {
        frames: 100,
        text: vec![text(0, 50, "a"), text(50, 100, "b")],
        style: vec![style(20, 60, code(1.0), 1.0)],
        ..Default::default()
    };
    input.parts[BodyPart::Legs] = vec![style(0, 100, code(3.0), 1.0)];
    let s = compile(&input);
    let part = s.slice(10..20).unwrap();
    assert_eq!(part.tokens, 10);
    for k in 0..10 {
        assert_eq!(part.text_at(k), s.text_at(k + 10));
        assert_eq!(part.style_at(k), s.style_at(k + 10));
        assert_eq!(part.text_mask[k], s.text_mask[k + 10]);
        for p in StyleSlot::ALL {
            assert_eq!(part.has_part_style(k, p), s.has_part_style(k + 10, p));
        }
    }
    assert_eq!(s.slice(0..s.tokens).unwrap(), s);
    assert_eq!(s.slice(5..5).unwrap().tokens, 0);
    assert!(matches!(
        s.slice(20..26),
        Err(ScoreError::SliceOutOfRange { tokens: 25, .. })
    ));
}

#[derive(Default)]
struct FakeCoder {
    asked: Vec<PathBuf>,
}

impl StyleCoder for FakeCoder {
    fn style_code(&mut self, clip: &Path) -> anyhow::Result<StyleCode> {
        self.asked.push(clip.to_path_buf());
        match clip.to_str() {
            Some("styles/elderly.bvh") => Ok(code(1.0)),
            Some("styles/active.bvh") => Ok(code(2.0)),
            _ => anyhow::bail!("no such clip"),
        }
    }
}

#[test]
fn clip_paths_resolve_once_per_clip() {
    let iv = |start, end, clip: &str| StyleInterval {
        blend_in: 0,
        start,
        end,
        code: PathBuf::from(clip),
        strength: 1.0,
    };
    let mut input = ClipScoreInput {
        frames: 400,
        text: vec![text(0, 400, "walk")],
        style: vec![iv(0, 400, "styles/elderly.bvh")],
        ..Default::default()
    };
    input.parts[BodyPart::LeftArm] = vec![iv(100, 300, "styles/active.bvh")];
    input.parts[BodyPart::Spine] = vec![iv(0, 100, "styles/elderly.bvh")];
    let mut coder = FakeCoder::default();
    let resolved = input.resolve(&mut coder).unwrap();
    assert_eq!(coder.asked.len(), 2);
    assert_eq!(resolved.style[0].code, code(1.0));
    assert_eq!(resolved.parts[BodyPart::LeftArm][0].code, code(2.0));
    assert_eq!(resolved.parts[BodyPart::LeftArm][0].start, 100);

    input.parts[BodyPart::Root] = vec![iv(0, 10, "styles/missing.bvh")];
    let e = input.resolve(&mut FakeCoder::default()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "style code of styles/missing.bvh: no such clip"
    );
}

#[test]
fn text_encoder_errors_are_reported() {
    struct Broken;
    impl TextEmbedder for Broken {
        fn embed(&mut self, prompts: &[&str]) -> anyhow::Result<Vec<TextEmbedding>> {
            Ok(vec![[0.0; TEXT_DIM]; prompts.len() + 1])
        }
    }
    let input = ScoreInput {
        frames: 8,
        text: vec![text(0, 8, "a")],
        ..Default::default()
    };
    assert!(matches!(
        Score::compile(&input, &mut Broken),
        Err(ScoreError::TextCount {
            expected: 1,
            got: 2
        })
    ));
}

#[test]
fn a_blend_cross_fades_around_the_boundary_and_a_zero_blend_is_the_hard_switch() {
    let input = |blend: i64| {
        let mut second_text = text(100, 200, "wave");
        second_text.blend_in = blend;
        let mut second_style = style(100, 200, code(1.0), 1.0);
        second_style.blend_in = blend;
        ScoreInput {
            frames: 200,
            text: vec![text(0, 100, "walk"), second_text],
            style: vec![style(0, 100, code(-1.0), 1.0), second_style],
            ..Default::default()
        }
    };
    let hard = compile(&input(0));
    // Zero: every token is its own interval's, exactly.
    let (walk, wave) = (fake_embedding("walk"), fake_embedding("wave"));
    for k in 0..hard.tokens {
        let want = if k < 25 { walk } else { wave };
        assert_eq!(prompt_at(&hard, k), Some(want), "token {k}");
    }
    let blended = compile(&input(40));
    // 40 frames around frame 100: tokens 20..30 mix, the rest are untouched.
    for k in (0..20).chain(30..50) {
        assert_eq!(blended.text_at(k), hard.text_at(k), "token {k}");
        assert_eq!(blended.style_at(k), hard.style_at(k), "token {k}");
    }
    let first = |s: &Score, k: usize| s.style_at(k)[0];
    let mut last = first(&blended, 19);
    for k in 20..30 {
        let v = first(&blended, k);
        assert!(
            v > last && v < first(&hard, 30),
            "token {k}: {v} after {last}"
        );
        last = v;
        let n: f32 = blended.text_at(k).iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-4, "unit embedding at token {k}");
    }
    assert!(blended.text_mask.iter().all(|&m| m));
}
