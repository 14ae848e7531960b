//! The `masks` backend: part labels that already exist (a recording's `<cam>/masks/` or its
//! ground-truth `parts/`, or another tool's output), supplied by the caller per image.

use crate::image::{LabelImage, RgbImage};
use crate::parse::{Detector, ParseError, Parser, PersonBox};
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

/// The `gt` detector: the box of each person's pixels in the view's instance mask (value k+1 =
/// person k), score 1. For upper-bound evaluations on recordings with ground truth, where the
/// frame source supplies the instance masks.
#[derive(Clone, Copy, Debug, Default)]
pub struct InstanceBoxDetector;

impl Detector for InstanceBoxDetector {
    fn name(&self) -> &str {
        "gt"
    }
    fn detect(&self, _image: &RgbImage) -> Result<Vec<PersonBox>, ParseError> {
        Err(ParseError::MissingInstances)
    }
    fn detect_view(&self, _image: &RgbImage, instances: Option<&LabelImage>) -> Result<Vec<PersonBox>, ParseError> {
        instances.map(boxes_from_instances).ok_or(ParseError::MissingInstances)
    }
}

/// Person boxes from an instance mask: the pixel bounds of each instance k+1 → box k.
pub fn boxes_from_instances(instances: &LabelImage) -> Vec<PersonBox> {
    let mut b: Vec<Option<[f32; 4]>> = vec![None; 256];
    let w = instances.width.max(1);
    for (i, &k) in instances.data.iter().enumerate() {
        if k == 0 {
            continue;
        }
        let (x, y) = ((i as u32 % w) as f32, (i as u32 / w) as f32);
        let e = &mut b[k as usize];
        *e = Some(match e {
            None => [x, y, x + 1.0, y + 1.0],
            Some(q) => [q[0].min(x), q[1].min(y), q[2].max(x + 1.0), q[3].max(y + 1.0)],
        });
    }
    b.into_iter().flatten().map(|box_px| PersonBox { box_px, score: 1.0 }).collect()
}
