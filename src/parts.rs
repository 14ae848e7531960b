//! The canonical body-part vocabulary (with the person's own left/right) and the coarser
//! Pascal-Person-Part grouping. Label images and labelled clouds store `Part as u8`;
//! 0 is background / not a person.

use serde::{Deserialize, Serialize};

/// Canonical part ids. `left`/`right` are the person's own sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Part {
    Background = 0,
    Head = 1,
    Torso = 2,
    UpperArmLeft = 3,
    UpperArmRight = 4,
    LowerArmLeft = 5,
    LowerArmRight = 6,
    HandLeft = 7,
    HandRight = 8,
    UpperLegLeft = 9,
    UpperLegRight = 10,
    LowerLegLeft = 11,
    LowerLegRight = 12,
    FootLeft = 13,
    FootRight = 14,
}

/// Number of canonical labels including background.
pub const NUM_PARTS: usize = 15;

/// Pascal-Person-Part classes (no left/right). Hands fold into lower arms, feet into lower legs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum PascalPart {
    Background = 0,
    Head = 1,
    Torso = 2,
    UpperArms = 3,
    LowerArms = 4,
    UpperLegs = 5,
    LowerLegs = 6,
}

pub const NUM_PASCAL_PARTS: usize = 7;

/// Which side of the body a part is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
    Centre,
}

impl Part {
    pub const ALL: [Part; NUM_PARTS] = [
        Part::Background,
        Part::Head,
        Part::Torso,
        Part::UpperArmLeft,
        Part::UpperArmRight,
        Part::LowerArmLeft,
        Part::LowerArmRight,
        Part::HandLeft,
        Part::HandRight,
        Part::UpperLegLeft,
        Part::UpperLegRight,
        Part::LowerLegLeft,
        Part::LowerLegRight,
        Part::FootLeft,
        Part::FootRight,
    ];
    /// The body parts (everything but background).
    pub fn body() -> &'static [Part] {
        &Self::ALL[1..]
    }
    pub fn from_u8(v: u8) -> Option<Part> {
        Self::ALL.get(v as usize).copied()
    }
    pub fn id(self) -> u8 {
        self as u8
    }
    pub fn name(self) -> &'static str {
        match self {
            Part::Background => "background",
            Part::Head => "head",
            Part::Torso => "torso",
            Part::UpperArmLeft => "upper_arm_left",
            Part::UpperArmRight => "upper_arm_right",
            Part::LowerArmLeft => "lower_arm_left",
            Part::LowerArmRight => "lower_arm_right",
            Part::HandLeft => "hand_left",
            Part::HandRight => "hand_right",
            Part::UpperLegLeft => "upper_leg_left",
            Part::UpperLegRight => "upper_leg_right",
            Part::LowerLegLeft => "lower_leg_left",
            Part::LowerLegRight => "lower_leg_right",
            Part::FootLeft => "foot_left",
            Part::FootRight => "foot_right",
        }
    }
    pub fn from_name(name: &str) -> Option<Part> {
        Self::ALL.iter().copied().find(|p| p.name() == name)
    }
    pub fn side(self) -> Side {
        use Part::*;
        match self {
            UpperArmLeft | LowerArmLeft | HandLeft | UpperLegLeft | LowerLegLeft | FootLeft => Side::Left,
            UpperArmRight | LowerArmRight | HandRight | UpperLegRight | LowerLegRight | FootRight => Side::Right,
            _ => Side::Centre,
        }
    }
    /// The part this one hangs from in the body's kinematic tree (torso: none; head, upper arms
    /// and upper legs hang from the torso).
    pub fn parent(self) -> Option<Part> {
        use Part::*;
        match self {
            Background | Torso => None,
            Head | UpperArmLeft | UpperArmRight | UpperLegLeft | UpperLegRight => Some(Torso),
            LowerArmLeft => Some(UpperArmLeft),
            LowerArmRight => Some(UpperArmRight),
            HandLeft => Some(LowerArmLeft),
            HandRight => Some(LowerArmRight),
            LowerLegLeft => Some(UpperLegLeft),
            LowerLegRight => Some(UpperLegRight),
            FootLeft => Some(LowerLegLeft),
            FootRight => Some(LowerLegRight),
        }
    }
    /// Whether one body's surface passes from part `a` to part `b` without crossing another part:
    /// the same body part, or a part and the one it hangs from (a knee joins an upper and a lower
    /// leg; a foot never touches its own upper leg, nor a left part a right one).
    pub fn joins(a: u8, b: u8) -> bool {
        match (Part::from_u8(a), Part::from_u8(b)) {
            (Some(Part::Background), _) | (_, Some(Part::Background)) | (None, _) | (_, None) => false,
            (Some(x), Some(y)) => x == y || x.parent() == Some(y) || y.parent() == Some(x),
        }
    }
    /// The same part on the other side of the body (identity for centre parts).
    pub fn mirrored(self) -> Part {
        use Part::*;
        match self {
            UpperArmLeft => UpperArmRight,
            UpperArmRight => UpperArmLeft,
            LowerArmLeft => LowerArmRight,
            LowerArmRight => LowerArmLeft,
            HandLeft => HandRight,
            HandRight => HandLeft,
            UpperLegLeft => UpperLegRight,
            UpperLegRight => UpperLegLeft,
            LowerLegLeft => LowerLegRight,
            LowerLegRight => LowerLegLeft,
            FootLeft => FootRight,
            FootRight => FootLeft,
            p => p,
        }
    }
    /// Pascal-Person-Part grouping of this part.
    pub fn pascal(self) -> PascalPart {
        use Part::*;
        match self {
            Background => PascalPart::Background,
            Head => PascalPart::Head,
            Torso => PascalPart::Torso,
            UpperArmLeft | UpperArmRight => PascalPart::UpperArms,
            LowerArmLeft | LowerArmRight | HandLeft | HandRight => PascalPart::LowerArms,
            UpperLegLeft | UpperLegRight => PascalPart::UpperLegs,
            LowerLegLeft | LowerLegRight | FootLeft | FootRight => PascalPart::LowerLegs,
        }
    }
    /// Display colour (RGB) used in overlays and the viewer.
    pub fn colour(self) -> [u8; 3] {
        PART_COLOURS[self as usize]
    }
}

impl PascalPart {
    pub const ALL: [PascalPart; NUM_PASCAL_PARTS] = [
        PascalPart::Background,
        PascalPart::Head,
        PascalPart::Torso,
        PascalPart::UpperArms,
        PascalPart::LowerArms,
        PascalPart::UpperLegs,
        PascalPart::LowerLegs,
    ];
    pub fn from_u8(v: u8) -> Option<PascalPart> {
        Self::ALL.get(v as usize).copied()
    }
    pub fn name(self) -> &'static str {
        match self {
            PascalPart::Background => "background",
            PascalPart::Head => "head",
            PascalPart::Torso => "torso",
            PascalPart::UpperArms => "upper_arms",
            PascalPart::LowerArms => "lower_arms",
            PascalPart::UpperLegs => "upper_legs",
            PascalPart::LowerLegs => "lower_legs",
        }
    }
    pub fn from_name(name: &str) -> Option<PascalPart> {
        Self::ALL.iter().copied().find(|p| p.name() == name)
    }
    /// A representative canonical part (the left one for limbs): used when a parser without
    /// left/right writes canonical labels before side resolution.
    pub fn canonical_left(self) -> Part {
        match self {
            PascalPart::Background => Part::Background,
            PascalPart::Head => Part::Head,
            PascalPart::Torso => Part::Torso,
            PascalPart::UpperArms => Part::UpperArmLeft,
            PascalPart::LowerArms => Part::LowerArmLeft,
            PascalPart::UpperLegs => Part::UpperLegLeft,
            PascalPart::LowerLegs => Part::LowerLegLeft,
        }
    }
}

const PART_COLOURS: [[u8; 3]; NUM_PARTS] = [
    [0, 0, 0],
    [230, 25, 75],
    [60, 180, 75],
    [255, 225, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
    [250, 190, 212],
    [0, 128, 128],
    [220, 190, 255],
    [170, 110, 40],
    [128, 0, 0],
];
