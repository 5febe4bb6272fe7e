//! What a joint name says it is: namespace and separators dropped, a side marker split off, and the
//! rest looked up in an alias table.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// What a joint name says it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Hips,
    SpineLike,
    Neck,
    Head,
    Clavicle,
    /// "Shoulder" is the clavicle in Mixamo/MotionBuilder rigs but the upper arm in CMU's: resolved
    /// per side by whether an `Arm`/`UpperArm` joint exists too.
    ShoulderWord,
    UpperArm,
    LowerArm,
    Hand,
    UpperLeg,
    LowerLeg,
    Foot,
    Toes,
}

/// A classified joint name; `priority` 0 is the preferred alias when several joints match one role
/// (e.g. `Hand` over `Wrist`, `Foot` over `Ankle`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NameClass {
    pub kind: Kind,
    pub side: Option<Side>,
    pub priority: u8,
}

/// Aliases without a side, after normalization and with trailing digits stripped.
const UNSIDED: &[(&str, Kind, u8)] = &[
    ("hips", Kind::Hips, 0),
    ("pelvis", Kind::Hips, 0),
    ("hip", Kind::Hips, 1),
    ("spine", Kind::SpineLike, 0),
    ("chest", Kind::SpineLike, 0),
    ("upperchest", Kind::SpineLike, 0),
    ("lowerback", Kind::SpineLike, 0),
    ("upperback", Kind::SpineLike, 0),
    ("back", Kind::SpineLike, 1),
    ("torso", Kind::SpineLike, 1),
    ("abdomen", Kind::SpineLike, 1),
    ("waist", Kind::SpineLike, 1),
    ("thorax", Kind::SpineLike, 1),
    ("neck", Kind::Neck, 0),
    ("lowerneck", Kind::Neck, 1),
    ("upperneck", Kind::Neck, 1),
    ("head", Kind::Head, 0),
];

/// Aliases that need a side marker (`Left…`, `L_…`, `…_l`, `….L`, CMU's `lhand`).
const SIDED: &[(&str, Kind, u8)] = &[
    ("clavicle", Kind::Clavicle, 0),
    ("collar", Kind::Clavicle, 0),
    ("collarbone", Kind::Clavicle, 0),
    ("shoulder", Kind::ShoulderWord, 0),
    ("arm", Kind::UpperArm, 0),
    ("upperarm", Kind::UpperArm, 0),
    ("uparm", Kind::UpperArm, 0),
    ("humerus", Kind::UpperArm, 0),
    ("forearm", Kind::LowerArm, 0),
    ("lowerarm", Kind::LowerArm, 0),
    ("lowarm", Kind::LowerArm, 0),
    ("elbow", Kind::LowerArm, 1),
    ("hand", Kind::Hand, 0),
    ("wrist", Kind::Hand, 1),
    ("upleg", Kind::UpperLeg, 0),
    ("upperleg", Kind::UpperLeg, 0),
    ("thigh", Kind::UpperLeg, 0),
    ("femur", Kind::UpperLeg, 0),
    ("hip", Kind::UpperLeg, 1),
    ("leg", Kind::LowerLeg, 0),
    ("lowerleg", Kind::LowerLeg, 0),
    ("lowleg", Kind::LowerLeg, 0),
    ("calf", Kind::LowerLeg, 0),
    ("shin", Kind::LowerLeg, 0),
    ("knee", Kind::LowerLeg, 1),
    ("foot", Kind::Foot, 0),
    ("ankle", Kind::Foot, 1),
    ("toe", Kind::Toes, 0),
    ("toes", Kind::Toes, 0),
    ("toebase", Kind::Toes, 0),
    ("ball", Kind::Toes, 1),
];

/// Lowercase alphanumeric words of a name after its namespace (`mixamorig:`, `Armature|`).
pub fn name_tokens(name: &str) -> Vec<String> {
    let base = name.rsplit([':', '|']).next().unwrap_or(name);
    base.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty())
        .map(|t| t.to_ascii_lowercase())
        .collect()
}

/// The name as matched: namespace dropped, lowercase, separators removed (`mixamorig:Left_Up-Leg`
/// → `leftupleg`).
pub fn normalize_name(name: &str) -> String {
    name_tokens(name).concat()
}

fn lookup(table: &[(&str, Kind, u8)], s: &str) -> Option<(Kind, u8)> {
    let find = |s: &str| table.iter().find(|e| e.0 == s).map(|e| (e.1, e.2));
    find(s).or_else(|| {
        let stripped = s.trim_end_matches(|c: char| c.is_ascii_digit());
        (!stripped.is_empty() && stripped.len() < s.len())
            .then(|| find(stripped))
            .flatten()
    })
}

fn classify_joined(s: &str) -> Option<NameClass> {
    if s.is_empty() {
        return None;
    }
    if let Some((kind, priority)) = lookup(UNSIDED, s) {
        return Some(NameClass {
            kind,
            side: None,
            priority,
        });
    }
    let mut splits: Vec<(Side, &str)> = Vec::new();
    for (word, side) in [("left", Side::Left), ("right", Side::Right)] {
        if let Some(rest) = s.strip_prefix(word) {
            splits.push((side, rest));
        }
        if let Some(rest) = s.strip_suffix(word) {
            splits.push((side, rest));
        }
    }
    // Single-letter markers (`lhand`, `uplegl`) only count when the rest is a known alias, so
    // `lowerback` never becomes a left "owerback".
    for (letter, side) in [("l", Side::Left), ("r", Side::Right)] {
        if let Some(rest) = s.strip_prefix(letter) {
            splits.push((side, rest));
        }
        if let Some(rest) = s.strip_suffix(letter) {
            splits.push((side, rest));
        }
    }
    splits.into_iter().find_map(|(side, rest)| {
        lookup(SIDED, rest).map(|(kind, priority)| NameClass {
            kind,
            side: Some(side),
            priority,
        })
    })
}

/// Classify a joint name. Leading words are dropped one at a time when the whole name is not an
/// alias, which handles rig prefixes such as `Bip01 L Thigh` or `Character1_LeftUpLeg`.
pub fn classify_name(name: &str) -> Option<NameClass> {
    let toks = name_tokens(name);
    (0..toks.len()).find_map(|start| classify_joined(&toks[start..].concat()))
}
