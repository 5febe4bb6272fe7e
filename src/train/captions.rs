//! Captions for the data set's ten content labels. They describe the action only, never the manner:
//! the style must come from the reference clip, which is the point of the method. A test checks that no
//! caption names a style word.

use crate::io::dataset::CONTENTS;

/// At least five paraphrases per content label, in `CONTENTS` order.
pub const CAPTIONS: [&[&str]; 10] = [
    // walk
    &[
        "a person walks forward",
        "someone walks straight ahead",
        "a person is walking",
        "walking forward in a straight line",
        "a person takes steps forward",
        "the character walks ahead",
    ],
    // walk-turn-left
    &[
        "a person walks and turns to the left",
        "someone walks forward and then turns left",
        "walking while turning left",
        "a person makes a left turn while walking",
        "the character walks and curves to the left",
        "a person walks in a turn towards the left",
    ],
    // walk-turn-right
    &[
        "a person walks and turns to the right",
        "someone walks forward and then turns right",
        "walking while turning right",
        "a person makes a right turn while walking",
        "the character walks and curves to the right",
        "a person walks in a turn towards the right",
    ],
    // run
    &[
        "a person runs forward",
        "someone is running ahead",
        "a person jogs forward",
        "running straight ahead",
        "the character runs",
        "a person runs in a straight line",
    ],
    // wave-both-hands
    &[
        "a person waves with both hands",
        "someone waves both arms",
        "waving both hands in greeting",
        "a person raises both hands and waves",
        "the character waves with two hands",
        "a person waves hello with both hands",
    ],
    // wave-left-hand
    &[
        "a person waves with the left hand",
        "someone waves their left hand",
        "waving the left hand in greeting",
        "a person raises the left hand and waves",
        "the character waves with its left arm",
        "a person waves hello with the left hand",
    ],
    // wave-right-hand
    &[
        "a person waves with the right hand",
        "someone waves their right hand",
        "waving the right hand in greeting",
        "a person raises the right hand and waves",
        "the character waves with its right arm",
        "a person waves hello with the right hand",
    ],
    // raise-up-both-hands
    &[
        "a person raises both hands",
        "someone lifts both arms up",
        "raising both hands above the head",
        "a person puts both hands up in the air",
        "the character lifts both arms overhead",
        "a person raises both arms up",
    ],
    // raise-up-left-hand
    &[
        "a person raises the left hand",
        "someone lifts the left arm up",
        "raising the left hand above the head",
        "a person puts the left hand up in the air",
        "the character lifts its left arm overhead",
        "a person raises the left arm up",
    ],
    // raise-up-right-hand
    &[
        "a person raises the right hand",
        "someone lifts the right arm up",
        "raising the right hand above the head",
        "a person puts the right hand up in the air",
        "the character lifts its right arm overhead",
        "a person raises the right arm up",
    ],
];

/// The captions of a content label index.
pub fn captions(content: usize) -> &'static [&'static str] {
    CAPTIONS[content]
}

/// The first caption: the canonical prompt for evaluation and demos.
pub fn canonical(content: usize) -> &'static str {
    CAPTIONS[content][0]
}

pub fn content_names() -> &'static [&'static str] {
    &CONTENTS
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::dataset::STYLES;

    #[test]
    fn five_or_more_per_content_and_no_style_words() {
        let style_words = [
            "active",
            "elderly",
            "old",
            "exhausted",
            "tired",
            "feminine",
            "masculine",
            "normal",
            "youthful",
            "young",
            "energetic",
            "slow",
            "happy",
            "sad",
        ];
        for (c, caps) in CAPTIONS.iter().enumerate() {
            assert!(caps.len() >= 5, "{}", CONTENTS[c]);
            for cap in caps.iter() {
                for w in cap.split_whitespace() {
                    assert!(!style_words.contains(&w), "{cap:?} names a style");
                    assert!(!STYLES.contains(&w), "{cap:?} names a style");
                }
            }
        }
    }

    #[test]
    fn sided_captions_name_their_side() {
        for (c, caps) in CAPTIONS.iter().enumerate() {
            let name = CONTENTS[c];
            for cap in caps.iter() {
                if name.contains("left") {
                    assert!(cap.contains("left") && !cap.contains("right"), "{cap}");
                }
                if name.contains("right") {
                    assert!(cap.contains("right") && !cap.contains("left"), "{cap}");
                }
            }
        }
    }
}
