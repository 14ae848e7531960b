//! Documented limits on what the readers of untrusted files accept.
//!
//! Every reader that takes a size, a count or a nesting depth from its input checks it against
//! these bounds (and against what the input's byte length can actually hold) before it allocates
//! anything, and refuses the rest with an error that names the file and the field. The defaults
//! are generous for real recordings and models and small enough that no single input can take
//! more than a few GiB of memory or more than a second of parsing.

/// Bounds on untrusted input. `Limits::default()` (the same as [`Limits::DEFAULT`]) is what the
/// readers use unless a caller passes its own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Largest image (width × height) decoded, read from the PNG/JPEG header before decoding.
    /// Default 50 MP (an 8K 7680×4320 frame is 33 MP).
    pub max_image_pixels: u64,
    /// Largest image side (pixels), in image headers, rig intrinsics and model input sizes.
    pub max_image_side_px: u32,
    /// Largest model input side (pixels) a parser/detector spec may ask for: fixed sizes,
    /// `long_side`, `stride`, `offset` (BodyPix runs at 481, YOLOX at 416 or 640; the input
    /// tensor and the activations grow with the square of it).
    pub max_model_input_side_px: u32,
    /// Most cameras in a rig (the fused point stores the camera index in a `u8`).
    pub max_cameras: usize,
    /// Most frames a recording may declare in `recording.yaml` (`frames`).
    pub max_frames: usize,
    /// Most frames counted from file names when there is no `recording.yaml` (a larger index is
    /// refused naming the file; write `recording.yaml` with `frames` to go beyond).
    pub max_frames_without_info: usize,
    /// Most vertices in a PLY file (also bounded by what the file's size can hold); 20 bytes of
    /// memory each once read.
    pub max_ply_vertices: u64,
    /// Largest npy array in an npz archive, in bytes decompressed and in bytes once decoded as
    /// 8-byte numbers (so a `u1` array holds at most a eighth of it in elements), checked from
    /// the archive's declared sizes and the npy header before anything is decompressed.
    /// Default 512 MiB (SMPL-X's largest array, `posedirs` in f8, is 122 MB).
    pub max_npz_entry_bytes: u64,
    /// Largest npy header (bytes); numpy writes 128 bytes or a few multiples.
    pub max_npy_header_bytes: usize,
    /// Widest numpy string element (characters) in an npz string array.
    pub max_npy_string_width: usize,
    /// Deepest nesting of YAML collections (`[`, `{`, indentation levels) in any YAML file.
    pub max_yaml_depth: usize,
    /// Largest YAML/JSON text file (bytes): rigs, recording.yaml, model specs, calibrations.
    pub max_text_file_bytes: u64,
    /// Largest focal length (pixels) in a rig.
    pub max_focal_px: f64,
    /// Largest camera distance from the world origin (metres) in a rig.
    pub max_translation_m: f64,
    /// Range of `depth_units_per_m` in a rig (1 = metres, 1000 = millimetres, 1e5 = 10 µm).
    pub min_depth_units_per_m: f64,
    pub max_depth_units_per_m: f64,
    /// Longest camera id (characters).
    pub max_camera_id_len: usize,
}

impl Limits {
    /// The default limits (see each field).
    pub const DEFAULT: Limits = Limits {
        max_image_pixels: 50_000_000,
        max_image_side_px: 16_384,
        max_model_input_side_px: 2048,
        max_cameras: 255,
        max_frames: 10_000_000,
        max_frames_without_info: 1_000_000,
        max_ply_vertices: 20_000_000,
        max_npz_entry_bytes: 512 << 20,
        max_npy_header_bytes: 64 << 10,
        max_npy_string_width: 4096,
        max_yaml_depth: 64,
        max_text_file_bytes: 64 << 20,
        max_focal_px: 1.0e6,
        max_translation_m: 1000.0,
        min_depth_units_per_m: 1.0,
        max_depth_units_per_m: 1.0e6,
        max_camera_id_len: 128,
    };
}

impl Default for Limits {
    fn default() -> Self {
        Limits::DEFAULT
    }
}

/// Deepest collection nesting of a YAML text, by a linear scan that needs no parse: flow
/// brackets (`[`, `{`) outside quotes and comments, plus block levels (each deeper indentation
/// and each `- ` that opens a sequence item on the same line). An over-estimate for odd
/// documents, exact for the flow-bracket bombs it is there to stop.
pub fn yaml_nesting_depth(text: &str) -> usize {
    let mut max_depth = 0usize;
    let mut flow = 0usize;
    // Indentation widths of the open block levels.
    let mut indents: Vec<usize> = Vec::new();
    for line in text.lines() {
        let bytes = line.as_bytes();
        let indent = bytes.iter().take_while(|&&b| b == b' ').count();
        let rest = &bytes[indent..];
        if flow == 0 && !rest.is_empty() && rest[0] != b'#' {
            while indents.last().is_some_and(|&i| i > indent) {
                indents.pop();
            }
            if indents.last() != Some(&indent) {
                indents.push(indent);
            }
            // "- - - x" opens one sequence per dash on the line.
            let mut dashes = 0;
            let mut k = 0;
            while k + 1 < rest.len() && rest[k] == b'-' && rest[k + 1] == b' ' {
                dashes += 1;
                k += 2;
                while k < rest.len() && rest[k] == b' ' {
                    k += 1;
                }
            }
            max_depth = max_depth.max(indents.len() + dashes);
        }
        // A quote opens a quoted scalar only where a value starts (after an indicator or at the
        // line start); elsewhere it is part of a plain scalar and brackets after it still count.
        let mut quote: Option<u8> = None;
        let mut prev = b' ';
        let mut last_sig = b'\n';
        for &b in rest {
            match quote {
                Some(q) => {
                    if b == q {
                        quote = None;
                    }
                }
                None => match b {
                    b'#' if prev == b' ' || prev == b'\t' => break,
                    b'"' | b'\'' if matches!(last_sig, b'\n' | b'[' | b'{' | b',' | b':' | b'-' | b'?') => quote = Some(b),
                    b'[' | b'{' => {
                        flow += 1;
                        max_depth = max_depth.max(indents.len() + flow);
                    }
                    b']' | b'}' => flow = flow.saturating_sub(1),
                    _ => {}
                },
            }
            prev = b;
            if b != b' ' && b != b'\t' {
                last_sig = b;
            }
        }
    }
    max_depth
}

/// Why a name taken from a file cannot be used as a path component or key, or None when it is a
/// plain name: 1 to `max_len` characters of ASCII letters, digits, `_`, `-` and `.`, not `.` or
/// `..` and not starting with `.`.
pub fn plain_name_problem(name: &str, max_len: usize) -> Option<String> {
    if name.is_empty() {
        return Some("is empty".into());
    }
    if name.chars().count() > max_len {
        return Some(format!("is longer than {max_len} characters"));
    }
    if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))) {
        return Some(format!(
            "{name:?} contains {c:?}: camera ids are plain names (ASCII letters, digits, '_', '-', '.')"
        ));
    }
    if name.starts_with('.') {
        return Some(format!("{name:?} starts with '.' (no hidden names, no '.' or '..')"));
    }
    None
}

/// Reads a text file of at most `max_bytes` bytes (a longer file is an `InvalidData` error
/// read no further than the limit).
pub fn read_text_capped(path: &std::path::Path, max_bytes: u64) -> std::io::Result<String> {
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)?.take(max_bytes + 1).read_to_string(&mut text)?;
    if text.len() as u64 > max_bytes {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("file is larger than the limit of {max_bytes} bytes"),
        ));
    }
    Ok(text)
}

/// Refuses YAML nested deeper than `max_depth` (see [`yaml_nesting_depth`]) before a parser
/// sees it: the YAML parser's cost on deeply nested flow collections grows much faster than the
/// text.
pub fn check_yaml_depth(text: &str, max_depth: usize) -> Result<(), String> {
    let depth = yaml_nesting_depth(text);
    if depth > max_depth {
        return Err(format!("YAML nested {depth} levels deep, over the limit of {max_depth}"));
    }
    Ok(())
}
