//! The `masks` backend: part labels that already exist (a recording's `<cam>/masks/` or its
//! ground-truth `parts/`, or another tool's output), supplied by the caller per image.

use crate::image::{LabelImage, RgbImage};
use crate::parse::{ParseError, Parser};
use crate::parts::NUM_PARTS;

/// Passes caller-supplied label images through, checked (size, ids) and optionally remapped.
#[derive(Clone, Debug)]
pub struct MaskParser {
    remap: [u8; 256],
}

impl Default for MaskParser {
    fn default() -> Self {
        let mut remap = [0u8; 256];
        for (i, r) in remap.iter_mut().enumerate() {
            *r = i as u8;
        }
        Self { remap }
    }
}

impl MaskParser {
    /// Masks already hold canonical [`crate::parts::Part`] ids.
    pub fn new() -> MaskParser {
        MaskParser::default()
    }

    /// Masks hold another vocabulary: `table[v]` is the canonical id of stored value `v`
    /// (values past the table's end are errors).
    pub fn with_remap(table: &[u8]) -> Result<MaskParser, ParseError> {
        let mut remap = [u8::MAX; 256];
        for (i, &t) in table.iter().enumerate().take(256) {
            if t as usize >= NUM_PARTS {
                return Err(ParseError::Config {
                    field: "masks.remap".into(),
                    message: format!("entry {i} = {t} is not a canonical part id"),
                });
            }
            remap[i] = t;
        }
        Ok(MaskParser { remap })
    }

    /// Checks and remaps one mask (`width`/`height`: the colour image it must match, if known).
    pub fn labels(&self, masks: &LabelImage, size: Option<(u32, u32)>) -> Result<LabelImage, ParseError> {
        if masks.channels != 1 {
            return Err(ParseError::MaskFormat {
                message: format!("mask has {} channels; label masks have 1", masks.channels),
            });
        }
        if let Some((w, h)) = size {
            if (masks.width, masks.height) != (w, h) {
                return Err(ParseError::MaskFormat {
                    message: format!("mask is {}x{}, the colour image {w}x{h}", masks.width, masks.height),
                });
            }
        }
        let mut out = masks.clone();
        for (i, v) in out.data.iter_mut().enumerate() {
            let m = self.remap[*v as usize];
            if m as usize >= NUM_PARTS {
                let (u, vv) = (i as u32 % masks.width, i as u32 / masks.width);
                return Err(ParseError::MaskFormat {
                    message: format!("value {} at pixel ({u}, {vv}) is not a part id", *v),
                });
            }
            *v = m;
        }
        Ok(out)
    }
}

impl Parser for MaskParser {
    fn name(&self) -> &str {
        "masks"
    }
    fn parse(&self, image: &RgbImage, masks: Option<&LabelImage>) -> Result<LabelImage, ParseError> {
        let m = masks.ok_or(ParseError::MissingMasks)?;
        self.labels(m, Some((image.width, image.height)))
    }
}
