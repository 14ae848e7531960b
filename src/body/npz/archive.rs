//! Checks an npz archive (a zip of `.npy` entries) from its own bytes before any array is read:
//! the zip central directory (names, declared sizes), and each entry's npy header (dtype, shape),
//! so that what the array decoder then allocates is bounded by the entry's declared size, that
//! declared size by [`Limits::max_npz_entry_bytes`], and the header is plain enough to parse in
//! linear time. Every check is a linear scan; nothing here allocates more than the archive's
//! central directory or [`Limits::max_npy_header_bytes`].

use super::inflate::{inflate_prefix, InflateError};
use crate::limits::Limits;
use std::io::{Read, Seek, SeekFrom};

/// One entry of the zip central directory.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: String,
    /// 0 = stored, 8 = deflate.
    pub method: u16,
    pub compressed_size: u64,
    pub uncompressed_size: u64,
    pub local_header_offset: u64,
}

/// The parts of an npy header this crate uses.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyHeader {
    /// The dtype string, e.g. `<f8`, `|u1`, `<U12`.
    pub descr: String,
    pub fortran_order: bool,
    pub shape: Vec<usize>,
    /// Bytes before the array data (magic, version, length field, header text).
    pub data_offset: usize,
    /// Bytes per element.
    pub item_size: usize,
}

fn le16(b: &[u8], at: usize) -> u64 {
    u16::from_le_bytes([b[at], b[at + 1]]) as u64
}
fn le32(b: &[u8], at: usize) -> u64 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as u64
}
fn le64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn read_at<R: Read + Seek>(r: &mut R, offset: u64, len: usize) -> Result<Vec<u8>, String> {
    r.seek(SeekFrom::Start(offset)).map_err(|e| format!("cannot seek: {e}"))?;
    let mut buf = Vec::new();
    r.by_ref()
        .take(len as u64)
        .read_to_end(&mut buf)
        .map_err(|e| format!("cannot read: {e}"))?;
    Ok(buf)
}

/// Reads the central directory. Refuses archives whose directory does not fit the file, that
/// span disks, or that name an entry twice (the array decoder and this check must agree on
/// which entry a name means).
pub fn read_directory<R: Read + Seek>(r: &mut R) -> Result<Vec<Entry>, String> {
    let file_len = r.seek(SeekFrom::End(0)).map_err(|e| format!("cannot seek: {e}"))?;
    let tail_len = file_len.min(22 + 65_535 + 20);
    let tail = read_at(r, file_len - tail_len, tail_len as usize)?;
    let eocd = (0..tail.len().saturating_sub(21))
        .rev()
        .find(|&i| tail[i..i + 4] == [0x50, 0x4b, 0x05, 0x06])
        .ok_or("not a zip archive (no end-of-central-directory record)")?;
    let e = &tail[eocd..];
    let (mut entries, mut cd_size, mut cd_offset) = (le16(e, 10), le32(e, 12), le32(e, 16));
    if le16(e, 4) != 0 || le16(e, 6) != 0 {
        return Err("multi-disk archives are not supported".into());
    }
    // Zip64: a locator right before the record points at the 64-bit record.
    if eocd >= 20 && tail[eocd - 20..eocd - 16] == [0x50, 0x4b, 0x06, 0x07] {
        let rec_off = le64(&tail, eocd - 20 + 8);
        let rec = read_at(r, rec_off, 56)?;
        if rec.len() < 56 || rec[..4] != [0x50, 0x4b, 0x06, 0x06] {
            return Err("bad zip64 end-of-central-directory record".into());
        }
        entries = le64(&rec, 32);
        cd_size = le64(&rec, 40);
        cd_offset = le64(&rec, 48);
    }
    if cd_offset.checked_add(cd_size).is_none_or(|end| end > file_len) {
        return Err(format!(
            "central directory ({cd_size} bytes at {cd_offset}) lies outside the {file_len}-byte file"
        ));
    }
    if entries > cd_size / 46 {
        return Err(format!("{entries} entries cannot fit a {cd_size}-byte central directory"));
    }
    let cd = read_at(r, cd_offset, cd_size as usize)?;
    let mut out: Vec<Entry> = Vec::with_capacity(entries as usize);
    let mut p = 0usize;
    for k in 0..entries {
        let h = cd
            .get(p..p + 46)
            .ok_or_else(|| format!("central directory entry {k} is cut short"))?;
        if h[..4] != [0x50, 0x4b, 0x01, 0x02] {
            return Err(format!("central directory entry {k} has a bad signature"));
        }
        let flags = le16(h, 8);
        let method = le16(h, 10) as u16;
        let (mut csize, mut usize_, mut offset) = (le32(h, 20), le32(h, 24), le32(h, 42));
        let (nlen, xlen, clen) = (le16(h, 28) as usize, le16(h, 30) as usize, le16(h, 32) as usize);
        let var = cd
            .get(p + 46..p + 46 + nlen + xlen + clen)
            .ok_or_else(|| format!("central directory entry {k} is cut short"))?;
        let name = String::from_utf8_lossy(&var[..nlen]).into_owned();
        // Zip64 extended information: the 64-bit values of the fields that read 0xFFFFFFFF.
        let mut x = &var[nlen..nlen + xlen];
        while x.len() >= 4 {
            let (id, len) = (le16(x, 0), le16(x, 2) as usize);
            let body = x.get(4..4 + len).ok_or_else(|| format!("entry '{name}': bad extra field"))?;
            if id == 1 {
                let mut q = 0;
                for field in [&mut usize_, &mut csize, &mut offset] {
                    if *field == 0xFFFF_FFFF {
                        if q + 8 > body.len() {
                            return Err(format!("entry '{name}': zip64 field is cut short"));
                        }
                        *field = le64(body, q);
                        q += 8;
                    }
                }
            }
            x = &x[4 + len..];
        }
        if flags & 1 != 0 {
            return Err(format!("entry '{name}' is encrypted"));
        }
        if out.iter().any(|o| o.name == name) {
            return Err(format!("entry '{name}' appears twice"));
        }
        out.push(Entry {
            name,
            method,
            compressed_size: csize,
            uncompressed_size: usize_,
            local_header_offset: offset,
        });
        p += 46 + nlen + xlen + clen;
    }
    Ok(out)
}

/// Reads and checks an entry's npy header; the array's bytes (shape × item size) must be exactly
/// what the entry declares it decompresses to, and at most `limits.max_npz_entry_bytes`.
pub fn check_entry<R: Read + Seek>(r: &mut R, e: &Entry, limits: &Limits) -> Result<NpyHeader, String> {
    let file_len = r.seek(SeekFrom::End(0)).map_err(|err| format!("cannot seek: {err}"))?;
    if e.uncompressed_size > limits.max_npz_entry_bytes {
        return Err(format!(
            "declares {} bytes decompressed, over the limit of {} bytes",
            e.uncompressed_size, limits.max_npz_entry_bytes
        ));
    }
    let local = read_at(r, e.local_header_offset, 30)?;
    if local.len() < 30 || local[..4] != [0x50, 0x4b, 0x03, 0x04] {
        return Err("bad local header".into());
    }
    let data_start = e.local_header_offset.saturating_add(30 + le16(&local, 26) + le16(&local, 28));
    if data_start.checked_add(e.compressed_size).is_none_or(|end| end > file_len) {
        return Err(format!("its {} compressed bytes run past the end of the file", e.compressed_size));
    }
    // The npy prefix first (magic, version, header length: 12 bytes), then exactly the header.
    let mut prefix = entry_prefix(r, e, data_start, 12.min(e.uncompressed_size as usize))?;
    if let Some(len) = declared_header_len(&prefix) {
        if len > limits.max_npy_header_bytes {
            return Err(format!(
                "npy header of {len} bytes is over the limit of {}",
                limits.max_npy_header_bytes
            ));
        }
        let start = if prefix[6] == 1 { 10 } else { 12 };
        prefix = entry_prefix(r, e, data_start, (start + len).min(e.uncompressed_size as usize))?;
    }
    let h = parse_npy_header(&prefix, limits)?;
    let count = h.shape.iter().try_fold(1u64, |a, &d| a.checked_mul(d as u64));
    let nbytes = count
        .and_then(|c| c.checked_mul(h.item_size as u64))
        .and_then(|b| b.checked_add(h.data_offset as u64));
    if count.is_some_and(|c| c.saturating_mul(8) > limits.max_npz_entry_bytes) {
        return Err(format!(
            "header shape {:?} has more elements than fit the limit of {} bytes as 8-byte numbers",
            h.shape, limits.max_npz_entry_bytes
        ));
    }
    match nbytes {
        Some(n) if n == e.uncompressed_size => Ok(h),
        Some(n) => Err(format!(
            "header says shape {:?} of '{}' ({n} bytes with the header), the entry holds {} bytes",
            h.shape, h.descr, e.uncompressed_size
        )),
        None => Err(format!("header shape {:?} of '{}' overflows", h.shape, h.descr)),
    }
}

/// The header length field of an npy prefix (≥ 12 bytes), when the magic and version are right.
fn declared_header_len(prefix: &[u8]) -> Option<usize> {
    if prefix.len() < 12 || &prefix[..6] != b"\x93NUMPY" {
        return None;
    }
    match prefix[6] {
        1 => Some(le16(prefix, 8) as usize),
        2 | 3 => Some(le32(prefix, 8) as usize),
        _ => None,
    }
}

/// The first `want` decompressed bytes of an entry.
fn entry_prefix<R: Read + Seek>(r: &mut R, e: &Entry, data_start: u64, want: usize) -> Result<Vec<u8>, String> {
    match e.method {
        0 => {
            if e.compressed_size != e.uncompressed_size {
                return Err(format!(
                    "stored entry declares {} bytes but holds {}",
                    e.uncompressed_size, e.compressed_size
                ));
            }
            read_at(r, data_start, want)
        }
        8 => {
            // Enough compressed bytes for `want` output bytes: a literal takes at most 15 bits,
            // and each block's code tables a few hundred bytes.
            let raw = read_at(r, data_start, (e.compressed_size as usize).min(2 * want + 4096))?;
            inflate_prefix(&raw, want).map_err(|err| match err {
                InflateError::Truncated => "its compressed data ends inside the npy header".to_string(),
                InflateError::Invalid(m) => format!("its compressed data is not valid deflate ({m})"),
            })
        }
        m => Err(format!("compression method {m} is not supported (stored or deflate)")),
    }
}

/// Element size of a plain numpy dtype string (`<f8`, `|u1`, `<U12`, `|S5`, `|b1`); None for
/// anything else.
pub fn item_size(descr: &str, limits: &Limits) -> Result<usize, String> {
    let body = descr.strip_prefix(['<', '>', '|', '=']).unwrap_or(descr);
    let (kind, digits) = body.split_at(body.len().min(1));
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("dtype '{descr}' is not a plain numeric or string dtype"));
    }
    // Digit runs too long for usize are as good as infinite: refused below as too wide.
    let n: usize = digits.parse().unwrap_or(usize::MAX);
    match kind {
        "f" if [2, 4, 8].contains(&n) => Ok(n),
        "i" | "u" if [1, 2, 4, 8].contains(&n) => Ok(n),
        "b" if n == 1 => Ok(1),
        "U" | "S" | "a" => {
            if n > limits.max_npy_string_width {
                return Err(format!(
                    "string dtype '{descr}' is wider than {} characters",
                    limits.max_npy_string_width
                ));
            }
            Ok(if kind == "U" { 4 * n } else { n })
        }
        _ => Err(format!("dtype '{descr}' is not supported")),
    }
}

/// Parses an npy header (`\x93NUMPY`, version, length, then a Python dict literal with
/// `descr`, `fortran_order`, `shape`) with a linear scanner that accepts only plain values:
/// quoted strings, `True`/`False`, tuples of integers.
pub fn parse_npy_header(bytes: &[u8], limits: &Limits) -> Result<NpyHeader, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an npy array (no \\x93NUMPY magic)".into());
    }
    let (len, start) = match bytes[6] {
        1 => (le16(bytes, 8) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (le32(bytes, 8) as usize, 12),
        v => return Err(format!("npy version {v} is not supported")),
    };
    if len > limits.max_npy_header_bytes {
        return Err(format!(
            "npy header of {len} bytes is over the limit of {}",
            limits.max_npy_header_bytes
        ));
    }
    let text = bytes.get(start..start + len).ok_or("npy header is cut short")?;
    let text = std::str::from_utf8(text).map_err(|_| "npy header is not text")?;
    let mut p = Scanner { s: text.as_bytes(), i: 0 };
    p.expect(b'{')?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    loop {
        p.ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string()?;
        p.ws();
        p.expect(b':')?;
        p.ws();
        match key.as_str() {
            "descr" => {
                descr = Some(
                    p.string()
                        .map_err(|_| "dtype is not a plain string (structured dtypes are not supported)")?,
                )
            }
            "fortran_order" => fortran = Some(p.boolean()?),
            "shape" => shape = Some(p.int_tuple()?),
            k => return Err(format!("npy header has an unknown key '{k}'")),
        }
        p.ws();
        if !p.eat(b',') {
            p.ws();
            p.expect(b'}')?;
            break;
        }
    }
    let descr = descr.ok_or("npy header has no 'descr'")?;
    let item_size = item_size(&descr, limits)?;
    Ok(NpyHeader {
        descr,
        fortran_order: fortran.ok_or("npy header has no 'fortran_order'")?,
        shape: shape.ok_or("npy header has no 'shape'")?,
        data_offset: start + len,
        item_size,
    })
}

struct Scanner<'a> {
    s: &'a [u8],
    i: usize,
}

impl Scanner<'_> {
    fn ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }
    fn eat(&mut self, b: u8) -> bool {
        if self.s.get(self.i) == Some(&b) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn expect(&mut self, b: u8) -> Result<(), String> {
        if self.eat(b) {
            Ok(())
        } else {
            Err(format!("npy header: expected '{}' at byte {}", b as char, self.i))
        }
    }
    fn string(&mut self) -> Result<String, String> {
        let q = match self.s.get(self.i) {
            Some(&q) if q == b'\'' || q == b'"' => q,
            _ => return Err(format!("npy header: expected a string at byte {}", self.i)),
        };
        let start = self.i + 1;
        let end = self.s[start..]
            .iter()
            .position(|&b| b == q || b == b'\\')
            .map(|k| start + k)
            .filter(|&k| self.s[k] == q)
            .ok_or("npy header: unterminated or escaped string")?;
        self.i = end + 1;
        Ok(String::from_utf8_lossy(&self.s[start..end]).into_owned())
    }
    fn boolean(&mut self) -> Result<bool, String> {
        for (word, v) in [(&b"True"[..], true), (&b"False"[..], false)] {
            if self.s[self.i..].starts_with(word) {
                self.i += word.len();
                return Ok(v);
            }
        }
        Err("npy header: fortran_order is not True or False".into())
    }
    fn int_tuple(&mut self) -> Result<Vec<usize>, String> {
        self.expect(b'(')?;
        let mut out = Vec::new();
        loop {
            self.ws();
            if self.eat(b')') {
                return Ok(out);
            }
            let start = self.i;
            while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                self.i += 1;
            }
            let digits = std::str::from_utf8(&self.s[start..self.i]).unwrap_or("");
            let d: usize = digits
                .parse()
                .map_err(|_| format!("npy header: shape entry at byte {start} is not a non-negative integer"))?;
            out.push(d);
            if out.len() > 32 {
                return Err("npy header: more than 32 dimensions".into());
            }
            self.ws();
            if !self.eat(b',') {
                self.ws();
                self.expect(b')')?;
                return Ok(out);
            }
        }
    }
}
